"""The per-scene metric cache: everything EPDMS scoring needs, so scoring never reads raw logs.

navsim `metric_caching/metric_cache.py` keeps one lzma pickle per token; we keep a `MetricCache`
dataclass of plain arrays and write batches of them as npz shards (no pickle):

    store = MetricCacheStore(workspace.metric_cache_dir("navtest"))
    store.write_shard([build_metric_cache(scene, map_api) for scene in scenes])
    cache = store.load(token)

Map geometry is stored per scene as WKB of the (unclipped) polygons that intersect the 100 m map
radius (navsim `map_radius=100`), never the whole map. Frames: global map frame unless stated.
"""

from __future__ import annotations

import dataclasses
import hashlib
import zipfile
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import shapely

from flowdrive_pipeline import atomic
from flowdrive_pipeline.errors import DataError

# nuPlan `TrackedObjectType` names in our code order; AGENT_TYPES are the first four
# (nuplan common/actor_state/tracked_objects_types.py).
TRACK_TYPES: tuple[str, ...] = (
    "vehicle",
    "pedestrian",
    "bicycle",
    "ego",
    "traffic_cone",
    "barrier",
    "czone_sign",
    "generic_object",
)
NUM_AGENT_TYPES = 4
# Drivable polygon kinds (navsim PDMDrivableMap: ROADBLOCK, INTERSECTION, CARPARK_AREA).
ROADBLOCK, INTERSECTION, CARPARK = 0, 1, 2
# Lane polygon kinds (LANE, LANE_CONNECTOR).
LANE, LANE_CONNECTOR = 0, 1
NUM_SIM_STEPS = 41  # 0..4 s at 10 Hz
CACHE_FORMAT = 1


@dataclass
class MetricCache:
    """One scene. Ego state vectors are (x, y, heading, vx, vy, ax, ay): global rear-axle pose,
    velocity and acceleration in the ego frame (OpenScene `ego_dynamic_state`)."""

    token: str
    log_name: str
    map_name: str
    timestamp: int  # µs
    previous_token: str | None  # the frame 0.5 s earlier in the same log (EC), None if none
    ego_state: np.ndarray  # (7,)
    human_trajectory: np.ndarray  # (8, 3) logged future, current ego frame
    past_human_states: np.ndarray  # (4, 7) at -1.5, -1.0, -0.5, 0 s
    agent_boxes: np.ndarray  # (41, N, 5) centre x, y, heading, length, width; NaN = absent
    agent_types: np.ndarray  # (N,) int8 index into TRACK_TYPES
    agent_speed: np.ndarray  # (N,) speed in the track's first frame (stopped status, §8)
    agent_first_pose: np.ndarray  # (N, 3) the track's first-frame centre pose (§8)
    track_ids: np.ndarray  # (N,) str
    light_connector_ids: np.ndarray  # (L,) on-route lane connectors that carry a light
    light_polygons: np.ndarray  # (L,) shapely Polygons
    red_light_mask: np.ndarray  # (41, L) bool: red at that 10 Hz step (2 Hz statuses repeated)
    route_lane_ids: np.ndarray  # (R,) int64 on-route lane and lane-connector ids
    lane_ids: np.ndarray  # (M,) int64 lanes and lane connectors within the map radius
    lane_kinds: np.ndarray  # (M,) int8 LANE / LANE_CONNECTOR
    lane_polygons: np.ndarray  # (M,) shapely Polygons
    drivable_kinds: np.ndarray  # (D,) int8 ROADBLOCK / INTERSECTION / CARPARK
    drivable_polygons: np.ndarray  # (D,) shapely Polygons
    centerline: np.ndarray  # (P, 2) PDM-Closed route centerline
    pdm_trajectory: np.ndarray  # (41, 3) PDM-Closed reference rear-axle poses, 0..4 s
    pdm_progress: float  # PDM-Closed raw progress x multiplier product (EP normaliser)

    @property
    def on_route_lane_polygons(self) -> np.ndarray:
        return self.lane_polygons[np.isin(self.lane_ids, self.route_lane_ids)]


_GEOMETRY_FIELDS = ("light_polygons", "lane_polygons", "drivable_polygons")
_STRING_FIELDS = ("token", "log_name", "map_name", "previous_token")
_FIELDS = tuple(f.name for f in dataclasses.fields(MetricCache))


def _pack_geometries(geoms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """WKB bytes of (G,) geometries as one uint8 buffer + (G + 1,) offsets (npz, no pickle)."""
    blobs = [shapely.to_wkb(g) for g in geoms]
    offsets = np.cumsum([0] + [len(b) for b in blobs]).astype(np.int64)
    return np.frombuffer(b"".join(blobs), np.uint8).copy(), offsets


def _unpack_geometries(buffer: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    raw = buffer.tobytes()
    blobs = [raw[offsets[i] : offsets[i + 1]] for i in range(len(offsets) - 1)]
    return np.asarray(shapely.from_wkb(blobs), dtype=object).reshape(-1)


def _to_arrays(cache: MetricCache, prefix: str) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for name in _FIELDS:
        value = getattr(cache, name)
        if name in _GEOMETRY_FIELDS:
            out[f"{prefix}{name}"], out[f"{prefix}{name}__offsets"] = _pack_geometries(value)
        elif name in _STRING_FIELDS:
            out[f"{prefix}{name}"] = np.asarray("" if value is None else value, dtype=str)
        elif name == "track_ids":
            out[f"{prefix}{name}"] = np.asarray(value, dtype=str).reshape(-1)
        else:
            out[f"{prefix}{name}"] = np.asarray(value)
    return out


def _from_arrays(data: np.lib.npyio.NpzFile, prefix: str) -> MetricCache:
    values: dict[str, object] = {}
    for name in _FIELDS:
        key = f"{prefix}{name}"
        if name in _GEOMETRY_FIELDS:
            values[name] = _unpack_geometries(data[key], data[f"{key}__offsets"])
        elif name in _STRING_FIELDS:
            values[name] = str(data[key])
        elif name in ("timestamp",):
            values[name] = int(data[key])
        elif name == "pdm_progress":
            values[name] = float(data[key])
        else:
            values[name] = data[key]
    values["previous_token"] = values["previous_token"] or None
    return MetricCache(**values)  # type: ignore[arg-type]


class MetricCacheStore:
    """A folder of npz shards (`shard-<hash>.npz`), each holding a batch of MetricCaches."""

    def __init__(self, directory: Path) -> None:
        self.directory = Path(directory)

    def _shards(self) -> list[Path]:
        return sorted(self.directory.glob("shard-*.npz")) if self.directory.exists() else []

    def write_shard(self, items: list[MetricCache]) -> None:
        """Write one shard atomically, named by a hash of its tokens (rewrites are idempotent)."""
        if not items:
            return
        tokens = [c.token for c in items]
        arrays: dict[str, np.ndarray] = {
            "tokens": np.asarray(tokens, dtype=str),
            "log_names": np.asarray([c.log_name for c in items], dtype=str),
            "format": np.asarray(CACHE_FORMAT),
        }
        for i, cache in enumerate(items):
            arrays.update(_to_arrays(cache, f"s{i}__"))
        name = hashlib.sha256("\n".join(sorted(tokens)).encode()).hexdigest()[:16]
        target = self.directory / f"shard-{name}.npz"
        with atomic.atomic_path(target) as tmp, open(tmp, "wb") as f:
            np.savez(f, **arrays)
        self.__dict__.pop("_header", None)

    @cached_property
    def _header(self) -> tuple[dict[str, tuple[Path, int]], dict[str, str]]:
        index: dict[str, tuple[Path, int]] = {}
        logs: dict[str, str] = {}
        for shard in self._shards():
            try:
                with np.load(shard, allow_pickle=False) as data:
                    for i, (token, log) in enumerate(
                        zip(data["tokens"].tolist(), data["log_names"].tolist(), strict=True)
                    ):
                        index[str(token)] = (shard, i)
                        logs[str(token)] = str(log)
            except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
                raise DataError(shard, f"unreadable metric-cache shard ({exc})") from exc
        return index, logs

    @property
    def _index(self) -> dict[str, tuple[Path, int]]:
        return self._header[0]

    def log_names(self) -> dict[str, str]:
        """token -> log name, without loading the caches."""
        return dict(self._header[1])

    def tokens(self) -> set[str]:
        return set(self._index)

    def load(self, token: str) -> MetricCache:
        if token not in self._index:
            raise DataError(self.directory, f"no metric cache for token {token}")
        shard, i = self._index[token]
        with np.load(shard, allow_pickle=False) as data:
            return _from_arrays(data, f"s{i}__")

    def load_many(self, tokens: list[str]) -> dict[str, MetricCache]:
        """Several tokens, opening each shard once."""
        by_shard: dict[Path, list[tuple[str, int]]] = {}
        for token in tokens:
            if token not in self._index:
                raise DataError(self.directory, f"no metric cache for token {token}")
            shard, i = self._index[token]
            by_shard.setdefault(shard, []).append((token, i))
        out: dict[str, MetricCache] = {}
        for shard, entries in by_shard.items():
            with np.load(shard, allow_pickle=False) as data:
                for token, i in entries:
                    out[token] = _from_arrays(data, f"s{i}__")
        return out

    def load_all(self) -> dict[str, MetricCache]:
        return self.load_many(sorted(self._index))
