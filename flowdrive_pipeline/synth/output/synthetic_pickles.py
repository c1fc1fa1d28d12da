"""OpenScene frame dicts -> navsim's synthetic scene pickle (`Scene.save_to_disk`).

    payload = scene_pickle(frames, num_history=4, num_future=8, rendered=("CAM_F0",),
                           original_scene=None, stage_one_token=t)

Top-level keys as navsim v2.2 `common/dataclasses.py::Scene.save_to_disk` (reference
navsim_v2_metrics.md §4.1 "Synthetic scenes"): `scene_metadata` (SceneMetadata as a dict),
`frames` (token, timestamp, roadblock_ids, traffic_lights, annotations, ego_status, lidar_path,
camera_dict), `extended_traffic_light_data`, `extended_detections_tracks`.

Our `frames` hold the history and the future (ego status = the expert's continuation, no
sensors), so a reader needs no map to rebuild them. navsim reads the `extended_*` lists only
past the end of `frames`: `NavSimScenario` (planning/scenario_builder/navsim_scenario.py) serves
frame index i >= len(frames) from `extended_*[i - len(frames)]`, a `DetectionsTracks` and a
`TrafficLightStatuses` (whose `.traffic_lights` it yields). So they hold the frames after the
window (`frames[num_history + num_future:]`), as nuPlan objects in the global frame
(navsim/nuplan_objects.py), pickled under nuPlan's names (navsim/foreign_pickle.py): plain
`pickle.load` with navsim installed gives the real objects, our restricted reader the stand-ins.
"""

from __future__ import annotations

import pickle
from typing import Any

import numpy as np

from flowdrive_pipeline.geometry import local_to_global
from flowdrive_pipeline.navsim.foreign_pickle import foreign_dumps
from flowdrive_pipeline.navsim.nuplan_objects import (
    NUPLAN_NAMES,
    DetectionsTracks,
    TrafficLightStatuses,
    detections_tracks,
    traffic_light_statuses,
)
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


def global_tracks(frame: dict[str, Any]) -> DetectionsTracks:
    """A frame's annotations as navsim's DetectionsTracks: boxes and velocities rotated by the
    ego heading and moved to the ego's global pose (navsim_scenario_utils.py
    `gt_boxes_oriented_box`, `rotate_vector`)."""
    anns = frame["anns"]
    boxes = np.asarray(anns["gt_boxes"], np.float64).reshape(-1, 7)
    pose = navsim_frame(frame, (), False)["ego_status"]["ego_pose"]
    poses = local_to_global(boxes[:, [0, 1, 6]], pose)  # (N, 3)
    velocity = np.asarray(anns["gt_velocity_3d"], np.float64).reshape(-1, 3)[:, :2]
    velocity = local_to_global(velocity, np.array([0.0, 0.0, pose[2]]))  # ego axes -> global
    return detections_tracks(
        np.column_stack([poses[:, :2], boxes[:, 2:6], poses[:, 2]]),
        [str(n) for n in anns["gt_names"]],
        velocity,
        list(anns["instance_tokens"]),
        list(anns["track_tokens"]),
        int(frame["timestamp"]),
    )


def frame_lights(frame: dict[str, Any]) -> TrafficLightStatuses:
    return traffic_light_statuses(frame["traffic_lights"], int(frame["timestamp"]))


def scene_pickle(
    frames: list[dict[str, Any]],
    num_history: int,
    num_future: int,
    rendered: tuple[str, ...],
    original_scene: str | None,
    stage_one_token: str,
) -> bytes:
    """The pickle bytes of one synthetic scene: `frames[num_history - 1]` is its current frame,
    the next `num_future` frames its future, any later ones go to the `extended_*` lists."""
    current = frames[num_history - 1]
    window, after = frames[: num_history + num_future], frames[num_history + num_future :]
    if len(window) != num_history + num_future:
        raise ValueError(f"{len(frames)} frames, need {num_history} + {num_future}")
    scene = {
        "scene_metadata": {
            "log_name": current["log_name"],
            "scene_token": current["token"],
            "map_name": current["map_location"],
            "initial_token": current["token"],
            "num_history_frames": num_history,
            "num_future_frames": num_future,
            # the original frame at the same time in the same log, and the stage-1 frame the
            # follow-up belongs to (navsim SceneMetadata comments)
            "corresponding_original_scene": original_scene,
            "corresponding_original_initial_token": stage_one_token,
        },
        "frames": [navsim_frame(f, rendered, k < num_history) for k, f in enumerate(window)],
        "extended_traffic_light_data": [frame_lights(f) for f in after],
        "extended_detections_tracks": [global_tracks(f) for f in after],
    }
    return foreign_dumps(scene, NUPLAN_NAMES, protocol=pickle.HIGHEST_PROTOCOL)
