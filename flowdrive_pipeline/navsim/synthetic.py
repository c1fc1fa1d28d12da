"""navsim's synthetic scene pickles (two-stage follow-ups) -> `Scene`.

    scene = read_synthetic_scene(raw / "navhard_two_stage/synthetic_scene_pickles/<token>.pkl",
                                 data_split="navhard_two_stage")

Format: navsim v2.2 `common/dataclasses.py::Scene.save_to_disk` / `load_from_disk` (reference
navsim_v2_metrics.md §4.1): `scene_metadata`, `frames` (token, timestamp, roadblock_ids,
traffic_lights, annotations, ego_status, lidar_path, camera_dict), `extended_traffic_light_data`,
`extended_detections_tracks`. Read through the restricted unpickler, like the logs, which maps
the nuPlan classes of the `extended_*` lists (synth/output/synthetic_pickles.py) to our stand-ins
(navsim/nuplan_objects.py); the scene is built from `frames` alone, so pickles of builder
version 1 (plain lists there) still read. Camera and
LiDAR paths are relative to `Workspace.sensor_blobs_dir(data_split)`
(`<raw>/<data_split>/sensor_blobs/`, navsim's `synthetic_sensor_path`).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.navsim.foreign_pickle import foreign_classes
from flowdrive_pipeline.navsim.logs import normalise_map_name, parse_cameras
from flowdrive_pipeline.navsim.nuplan_objects import NUPLAN_NAMES
from flowdrive_pipeline.navsim.safe_pickle import load_pickle
from flowdrive_pipeline.navsim.scene import Annotations, EgoStatus, Frame, Scene

SYNTHETIC_TOKEN_LENGTH = 17  # navsim metric_cache_processor.py: len(token) == 17 is synthetic
TOP_KEYS = ("scene_metadata", "frames", "extended_traffic_light_data", "extended_detections_tracks")
METADATA_KEYS = ("log_name", "scene_token", "map_name", "initial_token", "num_history_frames")


def is_synthetic_token(token: str) -> bool:
    return len(token) == SYNTHETIC_TOKEN_LENGTH


def _frame(raw: Mapping[str, Any], meta: Mapping[str, Any], map_name: str) -> Frame:
    status, anns = raw["ego_status"], raw["annotations"]
    lidar_path = raw.get("lidar_path")
    return Frame(
        token=str(raw["token"]),
        timestamp=int(raw["timestamp"]),
        log_name=str(meta["log_name"]),
        scene_token=str(meta["scene_token"]),
        map_name=map_name,
        roadblock_ids=tuple(int(r) for r in raw["roadblock_ids"]),
        traffic_lights=tuple((int(lc), bool(red)) for lc, red in raw["traffic_lights"]),
        ego=EgoStatus(
            pose=np.asarray(status["ego_pose"], np.float64).reshape(3),
            velocity=np.asarray(status["ego_velocity"], np.float64).reshape(2),
            acceleration=np.asarray(status["ego_acceleration"], np.float64).reshape(2),
            driving_command=np.asarray(status["driving_command"], np.float64).reshape(4),
        ),
        annotations=Annotations(
            boxes=np.asarray(anns["boxes"], np.float64).reshape(-1, 7),
            names=tuple(str(n) for n in anns["names"]),
            velocity_3d=np.asarray(anns["velocity_3d"], np.float64).reshape(-1, 3),
            track_tokens=tuple(str(t) for t in anns["track_tokens"]),
            instance_tokens=tuple(str(t) for t in anns.get("instance_tokens", ())),
        ),
        lidar_path=None if lidar_path is None else str(lidar_path),
        cameras=parse_cameras(raw.get("camera_dict") or {}),
    )


def _check(data: Any, path: Path) -> None:
    if not isinstance(data, dict):
        raise DataError(path, f"synthetic scene pickle holds {type(data).__name__}, not a dict")
    missing = [k for k in TOP_KEYS if k not in data]
    meta = data.get("scene_metadata", {})
    missing += [f"scene_metadata.{k}" for k in METADATA_KEYS if k not in meta]
    if missing:
        raise DataError(path, f"synthetic scene pickle lacks {', '.join(missing)}")
    for frame in data["frames"]:
        if frame.get("ego_status", {}).get("in_global_frame") is False:
            raise DataError(path, f"frame {frame.get('token')}: ego_status not in the global frame")


def original_scene_token(path: Path) -> str | None:
    """`scene_metadata.corresponding_original_scene` of a synthetic scene pickle: the final
    frame of the stage-1 scene it follows (navsim dataloader.py `filter_synthetic_scenes`)."""
    data = load_pickle(Path(path), foreign_classes(NUPLAN_NAMES))
    _check(data, Path(path))
    value = data["scene_metadata"].get("corresponding_original_scene")
    return None if value is None else str(value)


def read_synthetic_scene(path: Path, data_split: str) -> Scene:
    """One synthetic scene; its previous token is its history frame 0.5 s before the current
    one (the follow-up pair's other scene when they share a branch)."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "synthetic scene pickle not found")
    data = load_pickle(path, foreign_classes(NUPLAN_NAMES))
    _check(data, path)
    meta = data["scene_metadata"]
    map_name = normalise_map_name(str(meta["map_name"]), path)
    try:
        frames = tuple(_frame(raw, meta, map_name) for raw in data["frames"])
    except KeyError as exc:
        raise DataError(path, f"frame: missing key {exc.args[0]!r}") from None
    except (TypeError, ValueError, IndexError, AttributeError) as exc:
        raise DataError(path, f"frame: malformed value ({exc})") from None
    num_history = int(meta["num_history_frames"])
    if not 1 <= num_history <= len(frames):
        raise DataError(path, f"num_history_frames {num_history} but {len(frames)} frames")
    current = frames[num_history - 1]
    if current.token != str(meta["initial_token"]):
        raise DataError(path, f"initial_token {meta['initial_token']} is not frame {num_history}")
    previous = frames[num_history - 2] if num_history >= 2 else None
    return Scene(
        token=current.token,
        log_name=str(meta["log_name"]),
        map_name=map_name,
        data_split=data_split,
        frames=frames,
        num_history=num_history,
        previous_token=previous.token if previous is not None else None,
    )
