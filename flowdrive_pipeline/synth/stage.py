"""The synth stage: a procedural world written in the NAVSIM / OpenScene layout under raw/.

    manifest = run_synth(SynthConfig(logs=8, seed=0), Workspace.at("data"))

Logs are work items on a process pool (`parallel.run_items`, per-log work in `generate.py`);
each writes its sensor files, then its log pickle last, so an existing pickle marks a finished
log and an interrupted run resumes.
"""

from __future__ import annotations

import shutil
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flowdrive_pipeline import atomic
from flowdrive_pipeline.config import as_params, check_numbers
from flowdrive_pipeline.errors import ConfigError, DataError
from flowdrive_pipeline.manifest import Manifest, is_up_to_date, read_manifest
from flowdrive_pipeline.navsim.scenarios import write_scenario_tags
from flowdrive_pipeline.navsim.scene import (
    CAMERA_NAMES,
    MAP_LOCATIONS,
    NUM_FUTURE_FRAMES,
    NUM_HISTORY_FRAMES,
)
from flowdrive_pipeline.parallel import check_failure_rate, run_items
from flowdrive_pipeline.synth.generate import (
    LogJob,
    generate_log,
    write_maps,
    write_splits,
)
from flowdrive_pipeline.synth.map.roads import MAP_VERSION
from flowdrive_pipeline.synth.output.logs import LogIdentity
from flowdrive_pipeline.synth.output.tags import tag_counts
from flowdrive_pipeline.synth.traffic.scenarios.state import ScenarioRates
from flowdrive_pipeline.workspace import Workspace

STAGE = "synth"
PENDING = ".synth_pending.json"
BUILDER_VERSION = "15"  # bump when the generated world changes for the same parameters
# 2: scenario director and tags; 3: string roadblock ids, `lidar_info` PCD field, clouds always
#    written, visible signal heads, uncurated navtrain_all / navtest_all lists; 5: time-gap left
#    turns, traffic entering before red, 24 s green, the careful expert, red-light starts;
# 6: cameras not rendered (--cameras subset) are listed as {} in the frames, as navsim does;
# 7: the expert drives on at green until its commit distance, red starts turn red on arrival;
# 8: late firm stops, turns from any lane, overtaking; 9: red starts turn red 6-11 s out;
# 10: drivers brake for where a walking jaywalker will be in 2.5 s, so it steps out closer;
# 11: the ego overtakes while a cut-in is being set up (only a lead brake stops it)
# 12: the lead_brake tag counts leaders in every lane of the ego's window (the same logs)
# 13: no road closed by two blockages, no lane change into a lane blocked ahead, no overtaking
#     into a lane not 20 m freer than the ego's, slow cars let go once they cannot serve their
#     scenario
# 14: jaywalkers step out right behind a car passing the crossing, 95 % of them from between
#     parked cars (was 85 %); 15: none placed where it would cross a car parked on the far strip
MIN_FRAMES = NUM_HISTORY_FRAMES + NUM_FUTURE_FRAMES  # one scene
LAYOUTS = ("flowdrive", "navsim")


# the scenario parameters, in ScenarioRates' field order (synth/traffic/scenarios/state.py);
# each is a `flowdrive synth` flag
SCENARIO_PARAMS = ("cut_ins_per_min", "lead_brakes_per_min", "jaywalkers_per_min",
                   "occluded_share", "blockages_per_min", "carpark_exits_per_min",
                   "left_turn_weight", "oncoming_share", "traffic_lane_changes_per_min",
                   "red_start_share")  # fmt: skip
SCENARIO_SHARES = ("occluded_share", "oncoming_share", "red_start_share")  # in [0, 1]; rest >= 0


@dataclass
class SynthConfig:
    """Defaults: stages/synth.toml [params]."""

    logs: int = 24  # number of logs (one ego drive each)
    seed: int = 0  # the world is a pure function of the parameters and this seed
    frames_per_log: int = 60  # 2 Hz frames per log (60 = 30 s, 47 scenes)
    test_fraction: float = 0.2  # share of logs in the `test` data split (navtest)
    width: int = 640  # camera image size (px)
    height: int = 360
    # Cameras rendered; every frame lists all 8 (navsim `Cameras.from_camera_dict` needs all 8
    # keys and opens only those its sensor config names), so a subset loads with a config
    # naming only rendered cameras.
    cameras: str = ",".join(CAMERA_NAMES)
    lidar: bool = True  # write MergedPointCloud .pcd files
    preview: int = 0  # scene previews written to raw/previews/
    # splits as `splits/*.toml` + navsim YAMLs in `train_test_split/` (flowdrive), or as
    # navsim YAMLs only (navsim: the data root is exactly navsim's dataset/ plus its YAMLs)
    layout: str = "flowdrive"
    workers: int = 0  # worker processes (0: all cores)
    max_failure_rate: float = 0.0  # share of logs that may fail before the stage fails
    # interactive scenarios (synth/traffic/scenarios/), set up per minute of driving
    cut_ins_per_min: float = 4.0
    lead_brakes_per_min: float = 2.4
    jaywalkers_per_min: float = 3.5
    occluded_share: float = 0.95  # jaywalkers stepping out from between parked cars
    blockages_per_min: float = 1.5  # cone zones, broken-down and double-parked cars
    carpark_exits_per_min: float = 2.0
    left_turn_weight: float = 5.0  # ego's unprotected left turns (straight 0.8, right 1)
    oncoming_share: float = 1.0  # ego left turns that get oncoming traffic
    traffic_lane_changes_per_min: float = 0.5  # per traffic vehicle
    red_start_share: float = 0.25  # logs whose ego meets its first light on red

    @property
    def scenario_rates(self) -> ScenarioRates:
        """The scenario parameters in ScenarioRates' field order (SCENARIO_PARAMS)."""
        return ScenarioRates(*(getattr(self, name) for name in SCENARIO_PARAMS))

    @property
    def camera_list(self) -> tuple[str, ...]:
        return tuple(c.strip() for c in self.cameras.split(",") if c.strip())

    def validate(self) -> None:
        # the scenario bounds of ScenarioRates.validate, named as the flags are
        rates = [n for n in SCENARIO_PARAMS if n not in SCENARIO_SHARES]
        check_numbers(self, "synth", non_negative=("seed", *rates), fraction=SCENARIO_SHARES)
        if self.logs < 1:
            raise ConfigError(f"--logs must be >= 1, got {self.logs}")
        if self.frames_per_log < MIN_FRAMES:
            raise ConfigError(
                f"--frames-per-log must be >= {MIN_FRAMES} (one scene), got {self.frames_per_log}"
            )
        if not 0.0 <= self.test_fraction < 1.0:
            raise ConfigError(f"--test-fraction must be in [0, 1), got {self.test_fraction}")
        if self.width < 16 or self.height < 16:
            raise ConfigError(
                f"camera resolution {self.width}x{self.height} is too small (min 16x16)"
            )
        unknown = [c for c in self.camera_list if c not in CAMERA_NAMES]
        if unknown:
            raise ConfigError(
                f"--cameras: unknown camera(s) {unknown}; choose from {', '.join(CAMERA_NAMES)}"
            )
        if self.layout not in LAYOUTS:
            raise ConfigError(f"--layout must be one of {', '.join(LAYOUTS)}, got {self.layout!r}")
        if self.preview < 0 or self.workers < 0:
            raise ConfigError("--preview and --workers must be >= 0")
        if not 0.0 <= self.max_failure_rate <= 1.0:
            raise ConfigError(f"max_failure_rate must be in [0, 1], got {self.max_failure_rate}")


def log_jobs(workspace: Workspace, config: SynthConfig) -> list[LogJob]:
    """One job per log: maps round-robin over the locations, the last logs in `test`."""
    n_test = int(round(config.logs * config.test_fraction))
    if config.test_fraction > 0 and config.logs >= 2:
        n_test = max(n_test, 1)
    jobs = []
    for k in range(config.logs):
        split = "test" if k >= config.logs - n_test else "trainval"
        location = MAP_LOCATIONS[k % len(MAP_LOCATIONS)]
        ident = LogIdentity(f"synth-s{config.seed}-{k:04d}", location, config.seed, k)
        jobs.append(
            LogJob(
                str(workspace.root),
                split,
                ident,
                config.frames_per_log,
                config.width,
                config.height,
                config.camera_list,
                config.lidar,
                config.scenario_rates,
            )
        )
    return jobs


def expected_manifest(config: SynthConfig) -> Manifest:
    params = as_params(config)
    for key in ("workers", "preview", "max_failure_rate"):  # do not change the world
        params.pop(key)
    if params["layout"] == "flowdrive":  # the default keeps the manifests made before it
        params.pop("layout")
    return Manifest(STAGE, params, builder_version=BUILDER_VERSION)


def _prepare(workspace: Workspace, expected: Manifest) -> None:
    """Start clean unless an interrupted run with the same parameters can be resumed."""
    pending = workspace.raw / PENDING
    old = read_manifest(workspace.raw)
    ours = (old is not None and old.stage == STAGE) or pending.exists()
    if not ours and any((workspace.raw / sub).exists() for sub in ("navsim_logs", "sensor_blobs")):
        raise DataError(
            workspace.raw,
            "holds NAVSIM data not written by `flowdrive synth`; "
            "refusing to overwrite it (use another --workspace)",
        )
    resumable = pending.exists() and pending.read_text().strip() == expected.fingerprint
    if old is not None or not resumable:
        for sub in ("navsim_logs", "sensor_blobs", "splits", "train_test_split", "previews"):
            shutil.rmtree(workspace.raw / sub, ignore_errors=True)
        (workspace.raw / "manifest.json").unlink(missing_ok=True)
    atomic.write_text(pending, expected.fingerprint + "\n")


def run_synth(config: SynthConfig, workspace: Workspace) -> Manifest:
    """The whole world; skipped when `raw/manifest.json` was made with the same parameters."""
    expected = expected_manifest(config)
    if is_up_to_date(workspace.raw, expected):
        return read_manifest(workspace.raw) or expected
    _prepare(workspace, expected)
    write_maps(workspace)
    jobs = log_jobs(workspace, config)
    summaries, failures = [], {}
    for outcome in run_items(generate_log, jobs, workers=config.workers or None, desc="synth logs"):
        if outcome.ok:
            summaries.append(outcome.value)
        else:
            failures[outcome.item.ident.log_name] = outcome.error
    check_failure_rate(STAGE, failures, len(jobs), config.max_failure_rate)
    counts = write_splits(workspace, summaries, yaml_only=config.layout == "navsim")
    write_scenario_tags(workspace, {t: g for s in summaries for t, g in s["scene_tags"].items()})
    expected.counts = {
        "logs": len(summaries),
        "frames": sum(len(s["tokens"]) for s in summaries),
        "lane_changes": sum(s["lane_changes"] for s in summaries),
        "standstill_scenes": sum(s["standstill_scenes"] for s in summaries),
        **counts,
    }
    expected.failures = failures
    expected.extra = {
        "map_version": MAP_VERSION,
        "locations": list(MAP_LOCATIONS),
        "moving_fraction": float(np.mean([s["moving"] for s in summaries] or [0.0])),
        "scenario_tags": tag_counts(summaries),
        "scenario_events": _summed(s.get("scenario_events", {}) for s in summaries),
    }
    expected.write(workspace.raw)
    (workspace.raw / PENDING).unlink(missing_ok=True)
    return expected


def _summed(counts: Iterable[dict[str, int]]) -> dict[str, int]:
    out: dict[str, int] = {}
    for c in counts:
        for key, n in c.items():
            out[key] = out.get(key, 0) + n
    return dict(sorted(out.items()))


def remove_world(workspace: Workspace) -> None:
    shutil.rmtree(Path(workspace.raw), ignore_errors=True)
