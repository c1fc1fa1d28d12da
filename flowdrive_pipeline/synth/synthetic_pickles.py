"""OpenScene frame dicts -> navsim's synthetic scene pickle (`Scene.save_to_disk`).

    payload = scene_pickle(frames, num_history=4, rendered=("CAM_F0",), original=None, stage_one=t)

Top-level keys as navsim v2.2 `common/dataclasses.py::Scene.save_to_disk` (reference
navsim_v2_metrics.md §4.1 "Synthetic scenes"): `scene_metadata` (SceneMetadata as a dict),
`frames` (token, timestamp, roadblock_ids, traffic_lights, annotations, ego_status, lidar_path,
camera_dict), `extended_traffic_light_data`, `extended_detections_tracks`.

navsim keeps nuPlan objects in the two `extended_*` lists; we keep plain data (builtins and
numpy only, so the restricted unpickler reads them): per future frame the traffic lights as
(lane connector id, is_red) and the tracks as global boxes. Our frames list also carries the
future frames (ego status = the expert's continuation, no sensors), so a reader needs no map to
rebuild them; `navsim/synthetic.py` reads both.
"""

from __future__ import annotations

import pickle
from typing import Any

import numpy as np

from flowdrive_pipeline.geometry import local_to_global, rotation
from flowdrive_pipeline.navsim.scene import CAMERA_NAMES


def navsim_frame(frame: dict[str, Any], rendered: tuple[str, ...], sensors: bool) -> dict:
    """One `frames` entry; cameras not rendered (or frames without sensors) get `{}` as navsim
    writes for a camera without an image."""
    anns = frame["anns"]
    dynamic = np.asarray(frame["ego_dynamic_state"], np.float64)
    pose = np.array(
        [
            frame["ego2global_translation"][0],
            frame["ego2global_translation"][1],
            float(np.arctan2(frame["ego2global"][1, 0], frame["ego2global"][0, 0])),
        ]
    )
    return {
        "token": frame["token"],
        "timestamp": int(frame["timestamp"]),
        "roadblock_ids": [str(r) for r in frame["roadblock_ids"]],
        "traffic_lights": [(int(c), bool(red)) for c, red in frame["traffic_lights"]],
        "annotations": {
            "boxes": np.asarray(anns["gt_boxes"], np.float64),
            "names": [str(n) for n in anns["gt_names"]],
            "velocity_3d": np.asarray(anns["gt_velocity_3d"], np.float64),
            "instance_tokens": list(anns["instance_tokens"]),
            "track_tokens": list(anns["track_tokens"]),
        },
        "ego_status": {
            "ego_pose": pose,
            "ego_velocity": dynamic[:2].copy(),
            "ego_acceleration": dynamic[2:4].copy(),
            "driving_command": np.asarray(frame["driving_command"], np.int64),
            "in_global_frame": True,
        },
        "lidar_path": frame["lidar_path"] if sensors else None,
        "camera_dict": {
            name: dict(frame["cams"][name]) if sensors and name in rendered else {}
            for name in CAMERA_NAMES
        },
    }


def global_tracks(frame: dict[str, Any]) -> dict[str, Any]:
    """A frame's annotations in the global frame (navsim keeps DetectionsTracks global)."""
    anns = frame["anns"]
    boxes = np.asarray(anns["gt_boxes"], np.float64).reshape(-1, 7)
    pose = navsim_frame(frame, (), False)["ego_status"]["ego_pose"]
    poses = local_to_global(boxes[:, [0, 1, 6]], pose)  # (N, 3)
    velocity = np.asarray(anns["gt_velocity_3d"], np.float64).reshape(-1, 3)[:, :2]
    return {
        "timestamp": int(frame["timestamp"]),
        "boxes": np.column_stack([poses[:, :2], boxes[:, 2:6], poses[:, 2]]),
        "names": [str(n) for n in anns["gt_names"]],
        "velocity": velocity @ rotation(np.array(-pose[2])),  # ego axes -> global, (N, 2)
        "track_tokens": list(anns["track_tokens"]),
    }


def scene_pickle(
    frames: list[dict[str, Any]],
    num_history: int,
    rendered: tuple[str, ...],
    original_scene: str | None,
    stage_one_token: str,
) -> bytes:
    """The pickle bytes of one synthetic scene: `frames[num_history - 1]` is its current frame."""
    current = frames[num_history - 1]
    future = frames[num_history:]
    scene = {
        "scene_metadata": {
            "log_name": current["log_name"],
            "scene_token": current["token"],
            "map_name": current["map_location"],
            "initial_token": current["token"],
            "num_history_frames": num_history,
            "num_future_frames": len(future),
            # the original frame at the same time in the same log, and the stage-1 frame the
            # follow-up belongs to (navsim SceneMetadata comments)
            "corresponding_original_scene": original_scene,
            "corresponding_original_initial_token": stage_one_token,
        },
        "frames": [navsim_frame(f, rendered, k < num_history) for k, f in enumerate(frames)],
        "extended_traffic_light_data": [
            [(int(c), bool(red)) for c, red in f["traffic_lights"]] for f in future
        ],
        "extended_detections_tracks": [global_tracks(f) for f in future],
    }
    return pickle.dumps(scene, protocol=pickle.HIGHEST_PROTOCOL)
