"""Hand-built OpenScene frame dicts with known values, for the synthetic-pickle tests.

    frames = scene_frames(14)   # 4 history + 8 future + 2 extended, 0.5 s apart

Every frame: the ego at EGO_POSE (global), three annotations in the ego frame (a pedestrian,
a traffic cone, a vehicle: listed out of nuPlan's type order) and two lights (1049 red,
1050 green).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from flowdrive_pipeline.navsim.scene import CAMERA_NAMES

EGO_POSE = np.array([100.0, 50.0, np.pi / 2])  # facing +y: ego x -> global +y
T0_US = 1_620_000_000_000_000
NAMES = ["pedestrian", "traffic_cone", "vehicle"]
# local x, y, z, l, w, h, heading; the vehicle 10 m ahead, 2 m left, turned 0.1 rad
BOXES = np.array([
    [4.0, -3.0, 0.0, 0.6, 0.6, 1.8, 0.0],
    [3.0, -1.0, 0.0, 0.4, 0.4, 0.9, 0.0],
    [10.0, 2.0, 0.5, 4.6, 1.9, 1.6, 0.1],
])  # fmt: skip
VELOCITY = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [5.0, 0.0, 0.0]])  # ego axes
# the same, global: position = ego + R(pi/2) local, heading + pi/2, velocity R(pi/2) v
VEHICLE_GLOBAL = (98.0, 60.0, np.pi / 2 + 0.1)
VEHICLE_VELOCITY_GLOBAL = (0.0, 5.0)
PEDESTRIAN_VELOCITY_GLOBAL = (-1.0, 0.0)
LIGHTS = [(1049, True), (1050, False)]


def _camera(path: str) -> dict[str, Any]:
    return {"data_path": path, "sensor2lidar_rotation": np.eye(3),
            "sensor2lidar_translation": np.zeros(3), "cam_intrinsic": np.eye(3),
            "distortion": np.zeros(5)}  # fmt: skip


def openscene_frame(k: int) -> dict[str, Any]:
    """Frame k (0.5 s steps) in synth/output/logs.py's dict layout."""
    c, s = np.cos(EGO_POSE[2]), np.sin(EGO_POSE[2])
    ego2global = np.eye(4)
    ego2global[:2, :2] = [[c, -s], [s, c]]
    ego2global[:2, 3] = EGO_POSE[:2]
    return {
        "token": f"{k:017x}",
        "timestamp": T0_US + k * 500_000,
        "log_name": "log-test",
        "map_location": "us-ma-boston",
        "roadblock_ids": ["10", "11"],
        "traffic_lights": list(LIGHTS),
        "anns": {
            "gt_boxes": BOXES.copy(),
            "gt_names": list(NAMES),
            "gt_velocity_3d": VELOCITY.copy(),
            "instance_tokens": [f"inst{k}-{j}" for j in range(3)],
            "track_tokens": [f"track-{j}" for j in range(3)],
        },
        "ego_dynamic_state": [5.0, 0.0, 0.1, 0.0],
        "ego2global_translation": np.array([EGO_POSE[0], EGO_POSE[1], 0.0]),
        "ego2global": ego2global,
        "driving_command": [0, 1, 0, 0],
        "lidar_path": f"log-test/MergedPointCloud/{k:017x}.pcd",
        "cams": {name: _camera(f"log-test/{name}/{k}.jpg") for name in CAMERA_NAMES},
    }


def scene_frames(count: int) -> list[dict[str, Any]]:
    return [openscene_frame(k) for k in range(count)]
