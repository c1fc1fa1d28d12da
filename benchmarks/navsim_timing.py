"""navsim v2.2's metric caching and PDM scoring, timed per scene inside navsim's own environment.

    $NAVSIM_VENV/bin/python benchmarks/navsim_timing.py --filter filter.json [--max-scenes 5]

Only navsim's interpreter runs this file: it imports navsim and nuplan-devkit, which are not
dependencies of this project (nothing in flowdrive_pipeline or tests imports it).
`benchmarks/evaluate.py --world W --navsim-python PATH` writes the filter (the split's scene
filter with the tokens of the scenes our side loaded) and runs it with navsim's variables set:
OPENSCENE_DATA_ROOT (the world's raw/), NUPLAN_MAPS_ROOT, NUPLAN_MAP_VERSION.

For every scene, in the order `run_metric_caching.py` with `worker=sequential` caches them (one
`MetricCacheProcessor` for the whole chunk, `metric_caching/caching.py::cache_scenarios`), it
times with `time.process_time` (CPU of this process; OMP/BLAS threads pinned to 1):
- metric caching: `MetricCacheProcessor.compute_metric_cache(scenario)`, in memory (no pickle);
- scoring: `evaluate/pdm_score.py::pdm_score` of the constant-velocity agent's trajectory on that
  cache, human filter on, with the simulator, scorer, agent and proposal sampling of the hydra
  config `default_run_pdm_score` and the background traffic `run_pdm_score_one_stage.py` builds
  from it by default (`traffic_agents: non_reactive`, log replay: the one-stage scoring our
  scorer computes; the two-stage `run_pdm_score.py` takes the reactive IDM policy). EC (its
  `SceneAggregator`, run after all tokens) and the per-token result bookkeeping are left out,
  while our per-token figure includes EC and reading the cache: the ratio errs in navsim's
  favour.
Not timed: interpreter start-up and imports, log discovery and loading (`SceneLoader`), building
`Scene` / `NavSimScenario` / the agent input, and one warm-up scene (map layers are read lazily
on first use) through a separate processor, so the timed processor starts as navsim's does.

Prints one JSON object on the last line of stdout: per-scene caching ms and per-token scoring ms
keyed by token, their means and counts, and the scenes that raised (token: reason).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

try:  # navsim's interpreter only; anywhere else, say which one to use
    from hydra import compose, initialize_config_module
    from hydra.utils import instantiate
    from navsim.common.dataclasses import AgentInput, Scene, SceneFilter, SensorConfig
    from navsim.common.dataloader import SceneLoader
    from navsim.evaluate.pdm_score import pdm_score
    from navsim.planning.metric_caching.metric_cache_processor import MetricCacheProcessor
    from navsim.planning.scenario_builder.navsim_scenario import NavSimScenario
except ImportError as exc:
    sys.exit(f"navsim_timing.py: run it with navsim's interpreter (navsim v2.2 + nuplan-devkit), "
             f"e.g. via benchmarks/evaluate.py --navsim-python: {exc}")

CONFIG_MODULE = "navsim.planning.script.config"


def load_configs() -> tuple[Any, Any]:
    """run_metric_caching.py's and run_pdm_score.py's hydra configs, as their mains see them."""
    with initialize_config_module(f"{CONFIG_MODULE}.metric_caching", version_base=None):
        caching = compose("default_metric_caching", overrides=["train_test_split=navtest"])
    with initialize_config_module(f"{CONFIG_MODULE}.pdm_scoring", version_base=None):
        scoring = compose(
            "default_run_pdm_score",
            overrides=["train_test_split=navtest", "experiment_name=timing"],
        )
    return caching, scoring


def scene_filter(spec: dict) -> SceneFilter:
    return SceneFilter(
        num_history_frames=spec["num_history_frames"],
        num_future_frames=spec["num_future_frames"],
        frame_interval=spec["frame_interval"],  # None: non-overlapping, as navsim's null
        has_route=spec["has_route"],
        log_names=spec["log_names"],
        tokens=spec["tokens"],
    )


def load_scenarios(spec: dict, data_root: Path, maps_root: str, max_scenes: int | None) -> list:
    """(token, NavSimScenario, AgentInput) per scene, as cache_scenarios and run_pdm_score build
    them (no sensors); loading is outside the timed region."""
    filt = scene_filter(spec)
    sensors = SensorConfig.build_no_sensors()
    logs = data_root / "navsim_logs" / spec["data_split"]
    blobs = data_root / "sensor_blobs" / spec["data_split"]
    loader = SceneLoader(data_path=logs, original_sensor_path=blobs, scene_filter=filt,
                         sensor_config=sensors)  # fmt: skip
    out = []
    for token, frames in list(loader.scene_frames_dicts.items())[:max_scenes]:
        scene = Scene.from_scene_dict_list(
            frames, None, num_history_frames=filt.num_history_frames,
            num_future_frames=filt.num_future_frames, sensor_config=sensors,
        )  # fmt: skip
        # cache_scenarios passes map_version="nuplan-maps-v1.0" literally
        scenario = NavSimScenario(scene, map_root=maps_root, map_version="nuplan-maps-v1.0")
        agent_input = AgentInput.from_scene_dict_list(frames, blobs, filt.num_history_frames,
                                                      sensors)  # fmt: skip
        out.append((token, scenario, agent_input))
    return out


class Navsim:
    """The objects run_metric_caching.py and run_pdm_score.py build from their configs."""

    def __init__(self, caching: Any, scoring: Any) -> None:
        self.caching = caching
        self.simulator = instantiate(scoring.simulator)
        self.scorer = instantiate(scoring.scorer)
        self.traffic = instantiate(scoring.traffic_agents_policy.non_reactive,
                                   self.simulator.proposal_sampling)  # fmt: skip
        self.agent = instantiate(scoring.agent)
        self.agent.initialize()

    def processor(self) -> MetricCacheProcessor:
        return MetricCacheProcessor(
            cache_path=None,  # in memory: compute_metric_cache only, no dump
            force_feature_computation=self.caching.force_feature_computation,
            proposal_sampling=instantiate(self.caching.proposal_sampling),
        )

    def score(self, cache: Any, agent_input: AgentInput) -> Any:
        trajectory = self.agent.compute_trajectory(agent_input)
        start = time.process_time()
        pdm_score(cache, trajectory, self.simulator.proposal_sampling, self.simulator,
                  self.scorer, self.traffic)  # fmt: skip
        return time.process_time() - start


def time_scenes(navsim: Navsim, scenarios: list) -> dict:
    """CPU ms of caching and of scoring per scene; a scene that raises is recorded, not fatal."""
    processor = navsim.processor()
    cache_ms: dict[str, float] = {}
    score_ms: dict[str, float] = {}
    failures: dict[str, str] = {}
    for token, scenario, agent_input in scenarios:
        try:
            start = time.process_time()
            cache = processor.compute_metric_cache(scenario)
            cache_ms[token] = (time.process_time() - start) * 1e3
            # scored at once: the in-memory cache of one scene, as the pickle would hold it
            score_ms[token] = navsim.score(cache, agent_input) * 1e3
        except Exception as exc:  # noqa: BLE001 - navsim's own loops log and go on
            failures[token] = f"{type(exc).__name__}: {exc}"
    return {
        "cache_ms": cache_ms,
        "score_ms": score_ms,
        "failures": failures,
        "scenes": len(cache_ms),
        "tokens": len(score_ms),
        "ms_per_scene": sum(cache_ms.values()) / max(len(cache_ms), 1),
        "ms_per_token": sum(score_ms.values()) / max(len(score_ms), 1),
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--filter", type=Path, required=True,
                        help="JSON: data_split, log_names, tokens, num_history_frames, "
                             "num_future_frames, frame_interval, has_route")  # fmt: skip
    parser.add_argument("--max-scenes", type=int, help="time only the first N scenes")
    args = parser.parse_args(argv)
    spec = json.loads(args.filter.read_text())
    data_root = Path(os.environ["OPENSCENE_DATA_ROOT"])
    scenarios = load_scenarios(spec, data_root, os.environ["NUPLAN_MAPS_ROOT"], args.max_scenes)
    if not scenarios:
        sys.exit(f"{args.filter}: no scene of the filter in {data_root}")
    navsim = Navsim(*load_configs())
    token, scenario, agent_input = scenarios[0]
    navsim.score(navsim.processor().compute_metric_cache(scenario), agent_input)  # warm-up
    result = time_scenes(navsim, scenarios)
    result["threads"] = os.environ["OMP_NUM_THREADS"]
    print(json.dumps(result))


if __name__ == "__main__":
    main()
