"""The golden scene: one hand-built scene (tests/worlds/straight_road.py) whose fields, metric
cache and EPDMS are saved as data in tests/golden/ by scripts/regen_golden.py and compared by
tests/golden/test_golden.py.

The scene has something for every term: a slower lead car and an oncoming car (U_risk, NC, TTC),
a pedestrian and a cone off the lane, a red light on the route's connector 30 m ahead (TLC), and
a previous frame 0.5 s earlier in the same log (EC). The proposals cover the agents and a few
failure modes (hard stop, a lane change left, a swerve off the road).
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from flowdrive_pipeline.fields.scene_fields import FIELDS_VERSION, FieldParams, scene_fields
from flowdrive_pipeline.metric_cache import METRIC_CACHE_VERSION
from flowdrive_pipeline.metric_cache.builder import build_metric_cache
from flowdrive_pipeline.metric_cache.cache import MetricCache, MetricCacheStore
from flowdrive_pipeline.metrics.agents import agent_poses
from flowdrive_pipeline.metrics.epdms import SCORER_VERSION
from flowdrive_pipeline.metrics.stage import ScoreLog
from tests.worlds.straight_road import SceneSpec, Track, make_scene, straight_road_map

GOLDEN_DIR = Path(__file__).resolve().parent
FIELDS_FILE = GOLDEN_DIR / "fields.npz"
METRIC_CACHE_FILE = GOLDEN_DIR / "metric_cache.npz"
EPDMS_FILE = GOLDEN_DIR / "epdms.json"
VERSIONS_FILE = GOLDEN_DIR / "versions.json"  # the versions the files above were made with

# the version guarding each golden output, and where it lives
VERSIONS = {
    "fields": (FIELDS_VERSION, "FIELDS_VERSION in flowdrive_pipeline/fields/scene_fields.py"),
    "metric_cache": (METRIC_CACHE_VERSION,
                     "METRIC_CACHE_VERSION in flowdrive_pipeline/metric_cache/__init__.py"),
    "scorer": (SCORER_VERSION, "SCORER_VERSION in flowdrive_pipeline/metrics/epdms.py"),
}  # fmt: skip

TRACKS = [
    Track("lead", "vehicle", x=86.0, y=0.0, speed=3.0),
    Track("oncoming", "vehicle", x=120.0, y=7.0, heading=np.pi, speed=8.0),
    Track("walker", "pedestrian", x=80.0, y=-4.0, heading=np.pi / 2, speed=1.2, length=0.6,
          width=0.6),
    Track("cone", "traffic_cone", x=76.0, y=-2.6, length=0.4, width=0.4),
]  # fmt: skip


def _braking_future(x0: float) -> np.ndarray:
    """(10, 3) global poses at 0.5 .. 5 s: 9 m/s braking at 2.5 m/s^2 to a stop."""
    t = np.minimum(np.arange(1, 11) * 0.5, 9.0 / 2.5)
    return np.stack([x0 + 9.0 * t - 1.25 * t**2, np.zeros(10), np.zeros(10)], 1)


def golden_specs() -> tuple[SceneSpec, SceneSpec]:
    """(previous frame, current frame): the same drive 0.5 s apart in one log; the human (logged
    at constant speed in the previous frame) brakes behind the slow lead car in the current one,
    the constant-velocity agent hits it."""
    common = {"speed": 9.0, "tracks": TRACKS, "red_connectors": (31,), "log_name": "golden"}
    previous = SceneSpec(x=65.5, token="golden_prev", t0_us=999_500_000, **common)
    shifted = [Track(t.token, t.name, *_advance(t, 0.5), t.heading, t.speed, t.length, t.width)
               for t in TRACKS]  # fmt: skip
    current = SceneSpec(x=70.0, token="golden", previous_token="golden_prev",
                        human_future=_braking_future(70.0), **{**common, "tracks": shifted})
    return previous, current


def _advance(track: Track, dt: float) -> tuple[float, float]:
    pose = track.pose(dt)
    return float(pose[0]), float(pose[1])


def proposals(cache: MetricCache) -> dict[str, np.ndarray]:
    """(8, 3) ego-frame trajectories scored in the golden scene."""
    t = np.arange(1, 9) * 0.5
    zeros = np.zeros(8)
    return {
        "human": agent_poses("human", cache),
        "constant-velocity": agent_poses("constant-velocity", cache),
        "pdm-closed": agent_poses("pdm-closed", cache),
        "stop": np.stack([np.minimum(9.0 * t - 4.5 * t**2, 4.5), zeros, zeros], 1),
        "lane-change-left": np.stack([9.0 * t, 3.5 * np.clip(t / 3, 0, 1), zeros], 1),
        "off-road": np.stack([9.0 * t, -1.5 * t, np.full(8, -0.16)], 1),
    }


def compute_fields() -> dict[str, np.ndarray]:
    """The stored arrays of the current frame with the default (paper) parameters."""
    return scene_fields(make_scene(golden_specs()[1]), straight_road_map(), FieldParams())


def compute_metric_caches() -> dict[str, MetricCache]:
    road = straight_road_map()
    return {spec.token: build_metric_cache(make_scene(spec), road) for spec in golden_specs()}


def metric_cache_arrays(cache: MetricCache) -> dict[str, np.ndarray]:
    """A metric cache as numeric arrays: polygons as (G, 5) bounds + area, ids as strings."""
    out: dict[str, np.ndarray] = {}
    for name, value in vars(cache).items():
        if isinstance(value, np.ndarray) and value.dtype == object:  # shapely geometries
            geoms = value.reshape(-1)
            out[name] = np.column_stack([shapely.bounds(geoms).reshape(-1, 4),
                                         shapely.area(geoms)]) if len(geoms) else np.zeros((0, 5))
        elif value is None or isinstance(value, str):
            out[name] = np.asarray("" if value is None else value)
        else:
            out[name] = np.asarray(value)
    return out


def compute_epdms() -> dict[str, dict[str, float]]:
    """Per proposal (with and without navsim's human filter): the nine sub-metrics and EPDMS of
    the current frame, scored as `evaluate` scores it (metric cache shards on disk, the previous
    frame driving its human future, for EC)."""
    caches = compute_metric_caches()
    previous_poses = agent_poses("human", caches["golden_prev"])
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        MetricCacheStore(Path(tmp)).write_shard(list(caches.values()))
        for human_filter in (True, False):
            score = ScoreLog(Path(tmp), human_filter=human_filter)
            for name, poses in proposals(caches["golden"]).items():
                rows = score((sorted(caches), {"golden_prev": previous_poses, "golden": poses}))
                row = next(r for r in rows if r["token"] == "golden")
                key = name if human_filter else f"{name} (no human filter)"
                out[key] = {k: float(v) for k, v in row.items()
                            if k not in ("token", "valid", "reason")}  # fmt: skip
    return out


def compute_all() -> dict[str, Any]:
    caches = compute_metric_caches()
    arrays = {f"{token}/{k}": v for token, cache in caches.items()
              for k, v in metric_cache_arrays(cache).items()}  # fmt: skip
    return {"fields": compute_fields(), "metric_cache": arrays, "epdms": compute_epdms()}
