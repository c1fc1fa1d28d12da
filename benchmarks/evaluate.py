"""EPDMS scoring throughput: our vectorised scorer vs a per-step, per-agent shapely loop.

    .venv/bin/python benchmarks/evaluate.py [--scenes 40] [--baseline-scenes 6] [--vocab 8192]
    .venv/bin/python benchmarks/evaluate.py --world data --split navtest   # a generated world
    .venv/bin/python benchmarks/evaluate.py --world data --split navtest \
        --navsim-python /path/to/navsim-venv/bin/python [--passes 2]       # navsim, same run

With `--world`, the split's scenes are read from the raw layout and timed end to end: metric
caching (navsim's PDM-Closed, the default, and ours) and scoring per token (loading the cache,
preparation, simulation, sub-metrics, EC: the evaluate stage's work function, a log's scenes
as one batch), with ratios to the per-step loop below on the same scenes and to navsim v2.2's
figures recorded on this machine on a generated world's navtest scenes (CPU time of one
process, scoring in memory: 54 ms per token, 238 ms per scene of metric caching;
--navsim-ms-per-token / --navsim-ms-per-scene for other figures).

With `--navsim-python` (an interpreter with navsim v2.2 and nuplan-devkit installed, which this
project does not depend on), navsim itself is timed on the same scenes: benchmarks/
navsim_timing.py runs in that interpreter with navsim's variables pointing at the world, in
passes alternating with ours (ours, navsim, ours, navsim, ...) so both see the same load, and
each pass prints the same-run ratios (navsim's CPU ms over ours, per token and per scene) beside
the recorded-figure ones, then a summary over the passes. Our timing code is the same either way.

The baseline iterates like navsim's `pdm_scorer.py` (for each proposal and time step: build the
ego polygon, test every track, map polygon and the centreline with shapely) on the same
simulated states, so only the scoring differs, and checks both give the same NC/DAC/DDC/LK. It
skips TTC, TLC and HC, so its cost is a lower bound of such a loop.
Scenes are hand-built (tests/worlds/straight_road.py): a straight road, 12 moving vehicles, a cone.
Timings are CPU seconds of one process with numpy/BLAS threads pinned to 1 ("per core").
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import TypeVar  # noqa: E402

import numpy as np  # noqa: E402
import shapely  # noqa: E402

# the hand-built scenes live with the tests (tests/worlds/)
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flowdrive_pipeline.metric_cache.builder import build_metric_cache  # noqa: E402
from flowdrive_pipeline.metric_cache.cache import MetricCache  # noqa: E402
from flowdrive_pipeline.metric_cache.scorer import ScenePrep, SubScores  # noqa: E402
from flowdrive_pipeline.metrics.epdms import score_scenes, score_trajectories  # noqa: E402
from flowdrive_pipeline.pdm import geometry_ops as G  # noqa: E402
from flowdrive_pipeline.pdm.simulation import simulate_trajectories  # noqa: E402
from tests.worlds.straight_road import (  # noqa: E402
    SceneSpec,
    Track,
    constant_velocity_poses,
    make_scene,
    straight_road_map,
)


def make_caches(n: int, seed: int = 0) -> list[MetricCache]:
    rng = np.random.default_rng(seed)
    road = straight_road_map()
    caches = []
    for i in range(n):
        tracks = [
            Track(
                f"car{j}",
                "vehicle",
                float(rng.uniform(-30, 90)),
                float(rng.choice([0.0, 3.5, 7.0])),
                speed=float(rng.uniform(0, 12)),
            )
            for j in range(12)
        ]
        tracks.append(Track("cone", "traffic_cone", 60.0, -1.0, length=0.5, width=0.5))
        spec = SceneSpec(
            x=float(rng.uniform(-50, 0)),
            speed=float(rng.uniform(3, 12)),
            tracks=tracks,
            token=f"s{i}",
        )
        caches.append(build_metric_cache(make_scene(spec), road))
    return caches


def vocabulary(k: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.arange(1, 9) * 0.5
    speed = rng.uniform(0, 15, (k, 1))
    lateral = rng.normal(0, 1.5, (k, 1)) * (t / 4) ** 2
    return np.stack([speed * t, lateral, np.arctan2(np.gradient(lateral, axis=1), 1.0)], -1)


def baseline_scores(states: np.ndarray, cache: MetricCache) -> SubScores:
    """navsim-style loops: per proposal, per step, per track / polygon, shapely predicates."""
    num_b, num_t = states.shape[:2]
    coords = G.ego_coords(states)
    prep = ScenePrep.from_cache(cache)
    line = shapely.LineString(cache.centerline)
    tracks = prep.corners.shape[1]
    out = {k: np.ones(num_b) for k in ("nc", "dac", "ddc", "ttc", "lk")}
    progress = np.zeros(num_b)
    for b in range(num_b):
        collided: set[int] = set()
        oncoming = np.zeros(num_t)
        run = 0
        for t in range(num_t):
            ego = shapely.Polygon(coords[b, t, :4])
            center = shapely.Point(coords[b, t, 4])
            corners = [shapely.Point(p) for p in coords[b, t, :4]]
            covered = [any(poly.contains(c) for poly in prep.drivable) for c in corners]
            non_drivable = not all(covered)
            if non_drivable:
                out["dac"][b] = 0.0
            touched = [sum(lane.contains(c) for c in corners) for lane in prep.lane_polygons]
            multiple_lanes = sum(x > 0 for x in touched) > 1 and all(x != 4 for x in touched)
            in_isec = any(p.contains(center) for p in prep.intersections)
            on_route = any(p.contains(center) for p in prep.route_lanes)
            if t > 0 and not on_route and not in_isec:
                oncoming[t] = np.linalg.norm(coords[b, t, 4] - coords[b, t - 1, 4])
            if not in_isec:
                run = run + 1 if center.distance(line) > 0.5 else 0
                if run >= 20:
                    out["lk"][b] = 0.0
            for n in range(tracks):
                if not prep.present[t, n] or n in collided:
                    continue
                if ego.intersects(shapely.Polygon(prep.corners[t, n])):
                    stopped = np.hypot(states[b, t, 3], states[b, t, 4]) <= 0.05
                    if stopped:
                        collided.add(n)
                        continue
                    track = shapely.Polygon(prep.corners[t, n])
                    rel = track.centroid.coords[0] - states[b, t, :2]
                    cos = (
                        rel @ [np.cos(states[b, t, 2]), np.sin(states[b, t, 2])]
                    ) / np.linalg.norm(rel)
                    behind = np.arccos(np.clip(cos, -1, 1)) > np.deg2rad(150)
                    front = shapely.LineString(coords[b, t, [0, 3]]).intersects(track)
                    if prep.stopped[n] or (
                        not behind and (front or multiple_lanes or non_drivable)
                    ):
                        out["nc"][b] = min(out["nc"][b], 0.0 if prep.is_agent[n] else 0.5)
                    else:
                        collided.add(n)
        window = [oncoming[max(0, t - 10) : t + 1].sum() for t in range(num_t)]
        worst = max(window)
        out["ddc"][b] = 1.0 if worst < 2.0 else (0.5 if worst < 6.0 else 0.0)
        progress[b] = max(
            0.0,
            line.project(shapely.Point(coords[b, -1, 4]))
            - line.project(shapely.Point(coords[b, 0, 4])),
        )
    return SubScores(
        out["nc"],
        out["dac"],
        out["ddc"],
        np.ones(num_b),
        progress,
        out["ttc"],
        out["lk"],
        np.ones(num_b),
    )


def timed(fn, *args) -> tuple[float, object]:
    """CPU seconds of this process (threads pinned to 1): per-core cost, robust to a shared
    machine where wall-clock time includes waiting for a core."""
    start = time.process_time()
    value = fn(*args)
    return time.process_time() - start, value


def bench_scenes(caches: list[MetricCache], baseline_n: int) -> None:
    poses = [constant_velocity_poses(float(np.hypot(*c.ego_state[3:5])))[None] for c in caches]

    def ours_all() -> None:  # per-scene preparation (prepared polygons, KD-trees) included
        score_scenes(caches, poses)

    ours, _ = timed(ours_all)

    def base() -> None:
        for c, p in zip(caches[:baseline_n], poses[:baseline_n], strict=True):
            baseline_scores(
                simulate_trajectories(np.concatenate([p, c.human_trajectory[None]]), c.ego_state), c
            )

    theirs, _ = timed(base)
    rate, base_rate = len(caches) / ours, baseline_n / theirs
    print(
        f"scenes/s per core (1 trajectory + PDM ref + human): ours {rate:8.1f}   "
        f"baseline {base_rate:8.1f}   ratio {rate / base_rate:6.1f}x"
    )


def bench_vocab(cache: MetricCache, k: int, baseline_k: int) -> None:
    vocab = vocabulary(k)
    ours, result = timed(lambda: score_trajectories(cache, ScenePrep.from_cache(cache), vocab))
    sub = vocab[:baseline_k]
    theirs, base = timed(
        lambda: baseline_scores(simulate_trajectories(sub, cache.ego_state), cache)
    )
    agree = all(
        np.array_equal(result.metrics[m][:baseline_k], getattr(base, m))
        for m in ("nc", "dac", "ddc", "lk")
    )
    rate, base_rate = k / ours, baseline_k / theirs
    print(
        f"vocab K={k:5d}: {ours:6.2f} s/scene  proposals/s ours {rate:9.0f}   "
        f"baseline {base_rate:7.0f}   "
        f"ratio {rate / base_rate:6.1f}x   (NC/DAC/DDC/LK agree on {baseline_k}: {agree})"
    )


# navsim v2.2 on this machine (CPU time of one process; pdm_score in memory, and
# MetricCacheProcessor.compute_metric_cache), on a generated world's navtest scenes
NAVSIM_MS_PER_TOKEN = 54.0
NAVSIM_MS_PER_CACHED_SCENE = 238.0


@dataclass(frozen=True)
class WorldTiming:
    """Our CPU ms on a world's split: metric caching per scene (by PDM-Closed reference),
    scoring per token end to end, and the per-step loop per token on the first scenes."""

    cache_ms: dict[str, float]
    token_ms: float
    tokens: int
    loop_ms: float


def load_world(root: Path, split: str, max_scenes: int | None = None) -> tuple:
    """(split spec, scenes, maps by name, workspace) of a generated (or real) world; with
    `max_scenes`, the split's first scenes only."""
    from flowdrive_pipeline.navsim.maps import load_map
    from flowdrive_pipeline.navsim.splits import load_scenes, load_split
    from flowdrive_pipeline.workspace import Workspace

    ws = Workspace.at(root)
    spec = load_split(split, ws)
    scenes = list(load_scenes(ws, spec, progress=False))[:max_scenes]
    maps = {s.map_name: load_map(ws, s.map_name) for s in scenes}
    return spec, scenes, maps, ws


def time_world(scenes: list, maps: dict, baseline_n: int) -> WorldTiming:
    """Metric caching (navsim's PDM-Closed, the default, and ours) and per-token scoring."""
    from flowdrive_pipeline.metric_cache.cache import MetricCacheStore
    from flowdrive_pipeline.metrics.agents import agent_poses
    from flowdrive_pipeline.metrics.stage import ScoreLog, _work_items

    caches, cache_ms = {}, {}
    for reference in ("navsim", "ours"):
        build_metric_cache(scenes[0], maps[scenes[0].map_name], reference)  # warm
        seconds, built = timed(
            lambda r=reference: [build_metric_cache(s, maps[s.map_name], r) for s in scenes]
        )
        caches[reference] = built
        cache_ms[reference] = seconds / len(scenes) * 1e3
    with tempfile.TemporaryDirectory() as tmp:
        store = MetricCacheStore(Path(tmp))
        store.write_shard(caches["navsim"])
        loaded = store.load_all()
        poses = {t: agent_poses("constant-velocity", c) for t, c in loaded.items()}
        items = _work_items(store, poses)
        work = ScoreLog(Path(tmp), human_filter=True)
        for item in items:  # warm (savgol operators)
            work(item)
        seconds, _ = timed(lambda: [work(item) for item in items])
    few = caches["navsim"][:baseline_n]
    base_s, _ = timed(
        lambda: [
            baseline_scores(
                simulate_trajectories(
                    np.stack([agent_poses("constant-velocity", c), c.human_trajectory]),
                    c.ego_state,
                    c.timestamp,
                ),
                c,
            )
            for c in few
        ]
    )
    return WorldTiming(cache_ms, seconds / len(poses) * 1e3, len(poses), base_s / len(few) * 1e3)


def print_world(t: WorldTiming, split: str, navsim_ms_per_token: float,
                navsim_ms_per_scene: float) -> None:
    """Our figures with ratios to the recorded navsim figures and to the per-step loop."""
    for reference, ms in t.cache_ms.items():
        print(
            f"metric cache ({reference:6s} PDM-Closed): {ms:6.1f} ms/scene per core   "
            f"navsim {navsim_ms_per_scene:.0f} ms   ratio {navsim_ms_per_scene / ms:5.1f}x"
        )
    print(
        f"scoring {split} ({t.tokens} tokens, constant velocity): {t.token_ms:5.2f} ms/token "
        f"per core (load + prepare + simulate + score + EC)   navsim {navsim_ms_per_token:.0f} "
        f"ms   ratio {navsim_ms_per_token / t.token_ms:5.1f}x   per-step loop "
        f"{t.loop_ms:6.1f} ms   ratio {t.loop_ms / t.token_ms:5.1f}x"
    )


# --- navsim in the same run (--navsim-python) -----------------------------------------------

NAVSIM_TIMING = Path(__file__).resolve().parent / "navsim_timing.py"
NAVSIM_MAP_VERSION = "nuplan-maps-v1.0"  # navsim's run_*.sh and cache_scenarios use this one
T = TypeVar("T")
U = TypeVar("U")


@dataclass(frozen=True)
class NavsimTiming:
    """navsim's CPU ms per scene (metric caching) and per token (pdm_score), by token."""

    cache_ms: dict[str, float]
    score_ms: dict[str, float]
    failures: dict[str, str]

    @property
    def ms_per_scene(self) -> float:
        return sum(self.cache_ms.values()) / len(self.cache_ms)

    @property
    def ms_per_token(self) -> float:
        return sum(self.score_ms.values()) / len(self.score_ms)


def read_navsim_json(stdout: str, source: str = "navsim_timing.py") -> NavsimTiming:
    """The JSON object on navsim_timing.py's last stdout line (navsim and tqdm may print
    before it); a missing or empty result is a one-line error naming `source`."""
    lines = [line for line in stdout.splitlines() if line.strip()]
    try:
        data = json.loads(lines[-1])
        timing = NavsimTiming(dict(data["cache_ms"]), dict(data["score_ms"]),
                              dict(data["failures"]))  # fmt: skip
    except (IndexError, ValueError, KeyError, TypeError) as exc:
        sys.exit(f"{source}: no timing JSON on its last output line ({type(exc).__name__})")
    if not timing.cache_ms or not timing.score_ms:
        sys.exit(f"{source}: timed no scene (failures: {timing.failures})")
    return timing


def navsim_filter(spec, scenes: list) -> dict:
    """navsim's SceneFilter fields for exactly the scenes our side loaded."""
    return {
        "data_split": spec.data_split,
        "log_names": sorted({s.log_name for s in scenes}),
        "tokens": [s.token for s in scenes],
        "num_history_frames": spec.num_history_frames,
        "num_future_frames": spec.num_future_frames,
        "frame_interval": spec.frame_interval,
        "has_route": spec.has_route,
    }


def navsim_env(data_root: Path, maps_root: Path, exp_root: Path) -> dict[str, str]:
    """navsim's variables for the world, threads pinned to 1; our PYTHONPATH is dropped so the
    navsim interpreter sees only its own packages."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(
        OPENSCENE_DATA_ROOT=str(data_root),
        NUPLAN_MAPS_ROOT=str(maps_root),
        NUPLAN_MAP_VERSION=NAVSIM_MAP_VERSION,
        NAVSIM_EXP_ROOT=str(exp_root),
        OMP_NUM_THREADS="1",
        OPENBLAS_NUM_THREADS="1",
        MKL_NUM_THREADS="1",
    )
    return env


def run_navsim(python: Path, script: Path, filter_path: Path, env: dict[str, str]) -> NavsimTiming:
    """One navsim timing pass in its own interpreter (start-up is not part of its figures)."""
    proc = subprocess.run([str(python), str(script), "--filter", str(filter_path)],
                          env=env, capture_output=True, text=True)  # fmt: skip
    if proc.returncode != 0:
        tail = (proc.stderr.strip().splitlines() or ["(no stderr)"])[-1]
        sys.exit(f"{python} {script.name}: exit {proc.returncode}: {tail}")
    return read_navsim_json(proc.stdout, f"{python} {script.name}")


def alternate(passes: int, ours: Callable[[], T], navsim: Callable[[], U],
              on_pass: Callable[[int, T, U], None] | None = None) -> list[tuple[T, U]]:
    """ours, navsim, ours, navsim, ...: both sides see the same machine load, pass by pass."""
    results = []
    for i in range(passes):
        mine = ours()
        theirs = navsim()
        results.append((mine, theirs))
        if on_pass is not None:
            on_pass(i + 1, mine, theirs)
    return results


def same_run_ratios(ours: WorldTiming, theirs: NavsimTiming) -> dict[str, float]:
    """navsim's ms over ours: scoring per token, metric caching per scene by reference."""
    ratios = {"scoring": theirs.ms_per_token / ours.token_ms}
    for reference, ms in ours.cache_ms.items():
        ratios[f"cache ({reference} PDM-Closed)"] = theirs.ms_per_scene / ms
    return ratios


def print_pass(i: int, ours: WorldTiming, theirs: NavsimTiming, tokens: list[str], split: str,
               navsim_ms_per_token: float, navsim_ms_per_scene: float) -> None:
    load = " ".join(f"{x:.1f}" for x in os.getloadavg())
    print(f"--- pass {i} (load average {load}) ---")
    print_world(ours, split, navsim_ms_per_token, navsim_ms_per_scene)
    same = len(set(tokens) & set(theirs.cache_ms))
    print(
        f"navsim v2.2 same run: {theirs.ms_per_scene:6.1f} ms/scene metric caching, "
        f"{theirs.ms_per_token:6.1f} ms/token scoring per core   (same scenes timed: "
        f"{same}/{len(tokens)}, navsim failures {len(theirs.failures)})"
    )
    for name, ratio in same_run_ratios(ours, theirs).items():
        print(f"  same-run ratio, {name}: {ratio:5.1f}x")


def print_summary(results: list[tuple[WorldTiming, NavsimTiming]]) -> None:
    """Each same-run ratio over the passes (min - max), the figures to quote."""
    per_pass = [same_run_ratios(ours, theirs) for ours, theirs in results]
    print(f"--- same-run ratios over {len(results)} passes (navsim / ours, CPU ms) ---")
    for name in per_pass[0]:
        values = [r[name] for r in per_pass]
        print(f"  {name}: {min(values):5.1f}x - {max(values):5.1f}x  "
              f"({', '.join(f'{v:.1f}x' for v in values)})")  # fmt: skip


def bench_world(
    root: Path,
    split: str,
    baseline_n: int,
    navsim_ms_per_token: float = NAVSIM_MS_PER_TOKEN,
    navsim_ms_per_scene: float = NAVSIM_MS_PER_CACHED_SCENE,
    navsim_python: Path | None = None,
    passes: int = 2,
    max_scenes: int | None = None,
) -> None:
    """Metric caching and per-token scoring on a generated (or real) world's split; with
    `navsim_python`, alternated with navsim's own timings on the same scenes."""
    spec, scenes, maps, ws = load_world(root, split, max_scenes)
    if navsim_python is None:
        print_world(time_world(scenes, maps, baseline_n), split, navsim_ms_per_token,
                    navsim_ms_per_scene)  # fmt: skip
        return
    if spec.loads_synthetic:
        sys.exit(f"{split}: --navsim-python times one-stage splits (no synthetic scenes)")
    with tempfile.TemporaryDirectory() as tmp:
        filter_path = Path(tmp) / "filter.json"
        filter_path.write_text(json.dumps(navsim_filter(spec, scenes)))
        env = navsim_env(ws.raw, ws.raw_maps, Path(tmp))
        results = alternate(
            passes,
            lambda: time_world(scenes, maps, baseline_n),
            lambda: run_navsim(navsim_python, NAVSIM_TIMING, filter_path, env),
            on_pass=lambda i, ours, theirs: print_pass(
                i, ours, theirs, [s.token for s in scenes], split,
                navsim_ms_per_token, navsim_ms_per_scene,
            ),
        )  # fmt: skip
    print_summary(results)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=40)
    parser.add_argument("--baseline-scenes", type=int, default=6)
    parser.add_argument("--vocab", type=int, default=8192)
    parser.add_argument("--world", type=Path, help="a workspace with raw/ (generated or real)")
    parser.add_argument("--split", default="navtest")
    parser.add_argument("--max-scenes", type=int, help="with --world: the split's first N scenes")
    parser.add_argument("--navsim-ms-per-token", type=float, default=NAVSIM_MS_PER_TOKEN,
                        help="navsim's scoring CPU ms per token on this machine (ratio base)")
    parser.add_argument("--navsim-ms-per-scene", type=float, default=NAVSIM_MS_PER_CACHED_SCENE,
                        help="navsim's metric-caching CPU ms per scene on this machine")
    parser.add_argument("--navsim-python", type=Path,
                        help="navsim's interpreter: time navsim on the same scenes, alternating "
                             "with ours (benchmarks/navsim_timing.py); needs --world")
    parser.add_argument("--passes", type=int, default=2,
                        help="with --navsim-python: ours-then-navsim passes (at least 2)")
    args = parser.parse_args()
    if args.navsim_python is not None and (args.world is None or args.passes < 2):
        parser.error("--navsim-python needs --world and --passes of at least 2")
    if args.world is not None:
        bench_world(args.world, args.split, args.baseline_scenes, args.navsim_ms_per_token,
                    args.navsim_ms_per_scene, args.navsim_python, args.passes,
                    args.max_scenes)  # fmt: skip
        return
    caches = make_caches(args.scenes)
    score_scenes(caches[:2], [constant_velocity_poses(5.0)[None]] * 2)  # warm (savgol operators)
    bench_scenes(caches, args.baseline_scenes)
    bench_vocab(caches[0], 20, 20)
    bench_vocab(caches[0], args.vocab, 64)


if __name__ == "__main__":
    main()
