"""OpenScene log pickles -> `Frame`s -> NAVSIM `Scene`s (reference navsim_v2_metrics.md §4.1, §4.3).

    frames = read_log(path)                          # one log, parsed once per process
    scenes = log_scenes(path, num_history=4, num_future=10, frame_interval=1)

A log `navsim_logs/<data_split>/<log_name>.pkl` is a list of per-frame dicts at 2 Hz. Scenes are
cut as navsim `filter_scenes` does: windows of `num_history + num_future` frames every
`frame_interval` frames (None = non-overlapping), keyed by the frame at `num_history - 1`, windows
that are too short or whose current frame has no route dropped.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from flowdrive_pipeline.atomic import write_bytes
from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.geometry import quaternion_yaw
from flowdrive_pipeline.navsim.numpy_pickle import portable_dumps
from flowdrive_pipeline.navsim.safe_pickle import load_pickle
from flowdrive_pipeline.navsim.scene import (
    MAP_ALIASES,
    MAP_LOCATIONS,
    NUM_FUTURE_FRAMES,
    NUM_HISTORY_FRAMES,
    Annotations,
    Camera,
    EgoStatus,
    Frame,
    Scene,
)

# A predecessor frame counts as "0.5 s earlier" up to this gap (navsim pairs frames for EC
# within 0.55 s; reference navsim_v2_metrics.md §8).
PREVIOUS_FRAME_MAX_GAP_US = 550_000
_LOG_CACHE_SIZE = 64


def normalise_map_name(name: str, path: Path) -> str:
    """nuPlan location of a `map_location` value (`las_vegas` -> `us-nv-las-vegas-strip`)."""
    location = MAP_ALIASES.get(name, name)
    if location not in MAP_LOCATIONS:
        raise DataError(path, f"unknown map_location {name!r} (expected one of {MAP_LOCATIONS})")
    return location


def _quaternion_matrix(q: Sequence[float]) -> np.ndarray:
    """(3, 3) rotation of a (w, x, y, z) unit quaternion."""
    w, x, y, z = (float(v) for v in q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


class Interner:
    """Equal values of one log as one shared object. A log's camera calibrations, LiDAR mount,
    traffic-light states and track tokens repeat frame after frame, and the stages that list a
    split hold every scene's frames at once: sharing them, and copying arrays out of the
    unpickled buffers, cuts the parsed frames' memory 3-5.5x (benchmarks/scene_memory.py).
    Shared arrays are read-only, so a caller that writes to one fails instead of changing
    every frame."""

    def __init__(self) -> None:
        self._seen: dict[Any, Any] = {}

    def array(self, value: Any, *shape: int) -> np.ndarray:
        array = np.array(value, dtype=np.float64).reshape(shape)  # a copy owning its data
        shared = self._seen.setdefault((array.shape, array.tobytes()), array)
        shared.flags.writeable = False
        return shared

    def value(self, value: Any) -> Any:
        """`value` (hashable), or the equal one seen before."""
        return self._seen.setdefault(value, value)


def _lidar2ego(raw: Mapping[str, Any], interner: Interner) -> np.ndarray:
    """(4, 4) LiDAR-to-ego transform: `lidar2ego`, else from its translation and rotation."""
    if raw.get("lidar2ego") is not None:
        return interner.array(raw["lidar2ego"], 4, 4)
    transform = np.eye(4)
    if raw.get("lidar2ego_rotation") is not None:
        transform[:3, :3] = _quaternion_matrix(raw["lidar2ego_rotation"])
    if raw.get("lidar2ego_translation") is not None:
        transform[:3, 3] = np.asarray(raw["lidar2ego_translation"], dtype=np.float64)
    return interner.array(transform, 4, 4)


def _ego_status(raw: Mapping[str, Any]) -> EgoStatus:
    # navsim dataclasses.py: Scene._build_ego_status
    translation = raw["ego2global_translation"]
    pose = np.array([translation[0], translation[1], quaternion_yaw(raw["ego2global_rotation"])])
    dynamic = np.asarray(raw["ego_dynamic_state"], dtype=np.float64)  # (4,) vx, vy, ax, ay
    return EgoStatus(
        pose=pose.astype(np.float64),
        velocity=dynamic[:2].copy(),
        acceleration=dynamic[2:4].copy(),
        driving_command=np.asarray(raw["driving_command"], dtype=np.float64).reshape(4),
    )


def _annotations(anns: Mapping[str, Any], interner: Interner) -> Annotations:
    # navsim dataclasses.py: Scene._build_annotations
    def names(values: Any) -> tuple[str, ...]:
        return tuple(interner.value(str(v)) for v in values)

    return Annotations(
        boxes=np.array(anns["gt_boxes"], dtype=np.float64).reshape(-1, 7),  # (N, 7)
        names=names(anns["gt_names"]),
        velocity_3d=np.array(anns["gt_velocity_3d"], dtype=np.float64).reshape(-1, 3),  # (N, 3)
        track_tokens=names(anns["track_tokens"]),
        instance_tokens=names(anns.get("instance_tokens", ())),
    )


def parse_cameras(cams: Mapping[str, Any], interner: Interner | None = None) -> dict[str, Camera]:
    """The cameras of an OpenScene frame dict that have an image (navsim writes `{}` for a
    camera without one, e.g. in synthetic scene pickles)."""
    interner = interner or Interner()
    return {
        name: Camera(
            data_path=str(cam["data_path"]),
            sensor2lidar_rotation=interner.array(cam["sensor2lidar_rotation"], 3, 3),
            sensor2lidar_translation=interner.array(cam["sensor2lidar_translation"], 3),
            intrinsic=interner.array(cam["cam_intrinsic"], 3, 3),
            distortion=interner.array(cam.get("distortion", np.zeros(5)), -1),
        )
        for name, cam in cams.items()
        if cam
    }


def parse_frame(raw: Mapping[str, Any], path: Path, interner: Interner | None = None) -> Frame:
    """One OpenScene frame dict -> `Frame` (KeyError / ValueError propagate to `read_log`);
    `interner` shares equal values with the log's other frames."""
    interner = interner or Interner()
    lidar_path = raw.get("lidar_path")
    lights = (interner.value((int(lc), bool(red))) for lc, red in raw["traffic_lights"])
    return Frame(
        token=str(raw["token"]),
        timestamp=int(raw["timestamp"]),
        log_name=interner.value(str(raw["log_name"])),
        scene_token=interner.value(str(raw["scene_token"])),
        map_name=normalise_map_name(str(raw["map_location"]), path),
        roadblock_ids=interner.value(tuple(int(r) for r in raw["roadblock_ids"])),
        traffic_lights=interner.value(tuple(lights)),
        ego=_ego_status(raw),
        annotations=_annotations(raw["anns"], interner),
        lidar_path=None if lidar_path is None else str(lidar_path),
        cameras=parse_cameras(raw.get("cams") or {}, interner),
        lidar2ego=_lidar2ego(raw, interner),
    )


@lru_cache(maxsize=_LOG_CACHE_SIZE)
def _read_log_cached(path: str, mtime_ns: int, size: int) -> tuple[Frame, ...]:
    del mtime_ns, size  # cache key only: a rewritten log is parsed again
    return parse_log(Path(path))


def parse_log(path: Path) -> tuple[Frame, ...]:
    """All frames of one log pickle, parsed afresh (`read_log` keeps the last 64 logs): for
    the stages that read a split log by log and need each log once."""
    raw_frames = load_pickle(path)
    if not isinstance(raw_frames, list):
        raise DataError(path, f"log pickle holds {type(raw_frames).__name__}, expected a list")
    frames, interner = [], Interner()
    for index, raw in enumerate(raw_frames):
        try:
            frames.append(parse_frame(raw, Path(path), interner))
        except KeyError as exc:
            raise DataError(path, f"frame {index}: missing key {exc.args[0]!r}") from None
        except (TypeError, ValueError, IndexError, AttributeError) as exc:
            raise DataError(path, f"frame {index}: malformed value ({exc})") from None
    return tuple(frames)


def read_log(path: Path) -> tuple[Frame, ...]:
    """All frames of one log pickle, cached per process on (path, mtime, size).

    The frames' arrays are shared between callers: treat them as read-only.
    """
    path = Path(path)
    try:
        stat = path.stat()
    except OSError:
        raise DataError(path, "log pickle not found") from None
    return _read_log_cached(str(path.resolve()), stat.st_mtime_ns, stat.st_size)


def cut_scenes(
    frames: Sequence[Frame],
    data_split: str,
    num_history: int = NUM_HISTORY_FRAMES,
    num_future: int = NUM_FUTURE_FRAMES,
    frame_interval: int | None = 1,
    has_route: bool = True,
) -> list[Scene]:
    """Scenes of one log, as navsim dataloader.py `filter_scenes` / `split_list`."""
    num_frames = num_history + num_future
    step = num_frames if frame_interval is None else frame_interval  # SceneFilter.__post_init__
    if num_history < 1 or num_future < 0 or step < 1:
        raise ValueError(f"bad scene cut: history {num_history}, future {num_future}, step {step}")
    scenes = []
    for start in range(0, len(frames), step):
        window = tuple(frames[start : start + num_frames])
        if len(window) < num_frames:
            continue
        current_index = start + num_history - 1
        current = frames[current_index]
        if has_route and not current.roadblock_ids:
            continue
        previous = frames[current_index - 1] if current_index > 0 else None
        is_previous = previous is not None and (
            0 < current.timestamp - previous.timestamp <= PREVIOUS_FRAME_MAX_GAP_US
        )
        scenes.append(Scene(
            token=current.token,
            log_name=current.log_name,
            map_name=current.map_name,
            data_split=data_split,
            frames=window,
            num_history=num_history,
            previous_token=previous.token if is_previous else None,
        ))
    return scenes


def log_scenes(
    path: Path,
    num_history: int = NUM_HISTORY_FRAMES,
    num_future: int = NUM_FUTURE_FRAMES,
    frame_interval: int | None = 1,
    has_route: bool = True,
) -> list[Scene]:
    """Scenes of the log at `navsim_logs/<data_split>/<log_name>.pkl`."""
    path = Path(path)
    frames = read_log(path)
    return cut_scenes(frames, path.parent.name, num_history, num_future, frame_interval, has_route)


def log_paths(logs_dir: Path, log_names: Sequence[str] | None = None) -> list[Path]:
    """Sorted `<log>.pkl` paths in a `navsim_logs/<split>/` folder (optionally only `log_names`)."""
    logs_dir = Path(logs_dir)
    if not logs_dir.is_dir():
        raise DataError(logs_dir, "log folder not found")
    if log_names is None:
        return sorted(logs_dir.glob("*.pkl"))
    paths = [logs_dir / f"{name}.pkl" for name in log_names]
    missing = [p.name for p in paths if not p.is_file()]
    if missing:
        raise DataError(logs_dir, f"logs not found: {', '.join(missing[:5])}")
    return paths


def write_log(path: Path, frames: list[dict[str, Any]]) -> None:
    """Write a log pickle (list of OpenScene frame dicts) atomically; for the synthetic world.
    numpy 1.x (navsim's) and 2 both load it (navsim/numpy_pickle.py)."""
    write_bytes(path, portable_dumps(frames))
