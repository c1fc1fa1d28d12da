"""A simulated log as OpenScene frame dicts: every key of navsim_v2_metrics.md §4.1.

    frames = log_frames(record, network, LogIdentity(...), rigs)

Only builtins and numpy arrays go in, so navsim's (and our) restricted unpickler accepts the
pickle. Boxes and velocities are in the ego (rear-axle) frame of their frame.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from flowdrive_pipeline.geometry import global_to_local, rotation, yaw_quaternion
from flowdrive_pipeline.navsim.scene import CAMERA_NAMES
from flowdrive_pipeline.synth.map.roads import RoadNetwork
from flowdrive_pipeline.synth.sensors.rigs import LIDAR2EGO, CameraRig
from flowdrive_pipeline.synth.traffic.fleet import sample_chain
from flowdrive_pipeline.synth.traffic.world import STEPS_PER_FRAME, SimRecord

FRAME_INTERVAL_US = 500_000  # 2 Hz
ANNOTATION_RADIUS = 60.0  # m around the ego
COMMAND_DISTANCE = 20.0  # OpenScene driving_command.py: route point 20 m ahead
COMMAND_LATERAL = 2.0  # m, beyond which the command is left / right
START_TIMESTAMP_US = 1_620_000_000_000_000


def token(*parts: object) -> str:
    """Deterministic 16-hex token."""
    return hashlib.sha256("/".join(map(str, parts)).encode()).hexdigest()[:16]


@dataclass(frozen=True)
class LogIdentity:
    log_name: str
    map_location: str
    seed: int
    index: int  # log number within the world


def driving_command(
    chain: list[tuple[int, float]], network: RoadNetwork, pose: np.ndarray
) -> list[int]:
    """One-hot (left, forward, right, unknown) from the route point 20 m ahead (OpenScene)."""
    target, _, _ = sample_chain(chain, network, np.array([COMMAND_DISTANCE]))
    lateral = float(global_to_local(target[0, :2], pose)[1])
    if lateral > COMMAND_LATERAL:
        return [1, 0, 0, 0]
    if lateral < -COMMAND_LATERAL:
        return [0, 0, 1, 0]
    return [0, 1, 0, 0]


def route_roadblocks(record: SimRecord, step: int) -> list[str]:
    """Roadblocks and roadblock connectors the ego drives from `step` on (then as planned).

    Strings, as OpenScene writes them: nuPlan map object ids are strings, and navsim's
    `abstract_pdm_planner._load_route_dicts` looks each one up with `get_map_object(id_, ...)`.
    """
    groups = [int(g) for g in record.ego_group[step:]] + record.final_plan_groups
    return [str(g) for g in dict.fromkeys(groups)]  # in driving order, each once


def _se3(x: float, y: float, yaw: float, z: float = 0.0) -> np.ndarray:
    out = np.eye(4)
    out[:2, :2] = rotation(np.array(yaw))
    out[:3, 3] = (x, y, z)
    return out


def _quaternion_of(matrix: np.ndarray) -> np.ndarray:
    """(w, x, y, z) of a yaw-only rotation matrix."""
    return yaw_quaternion(float(np.arctan2(matrix[1, 0], matrix[0, 0])))


def annotations(snapshot: Any, pose: np.ndarray, frame_token: str, log_name: str) -> dict[str, Any]:
    """`anns` of one frame: agents within ANNOTATION_RADIUS in the ego frame."""
    boxes = snapshot.boxes
    near = np.linalg.norm(boxes[:, :2] - pose[:2], axis=1) < ANNOTATION_RADIUS
    local = global_to_local(boxes[near][:, [0, 1, 6]], pose)  # (N, 3)
    gt = np.column_stack([local[:, :2], boxes[near][:, 2:6], local[:, 2]])  # (N, 7)
    vel = snapshot.velocities[near] @ rotation(np.array(pose[2]))  # global -> ego axes, (N, 2)
    ids = [snapshot.track_ids[i] for i in np.flatnonzero(near)]
    names = [snapshot.names[i] for i in np.flatnonzero(near)]
    return {
        "gt_boxes": gt.astype(np.float64),
        "gt_names": np.array(names, dtype=object) if names else np.zeros(0, dtype=object),
        "gt_velocity_3d": np.column_stack([vel, np.zeros(len(vel))]).astype(np.float64),
        "instance_tokens": [token(frame_token, "instance", i) for i in ids],
        "track_tokens": [token(log_name, "track", i) for i in ids],  # stable across frames
    }


def camera_entries(log_name: str, frame_token: str, rigs: dict[str, CameraRig]) -> dict[str, Any]:
    """All 8 camera keys (navsim's `Cameras.from_camera_dict` indexes each one); a camera
    without a rig is not rendered and gets `{}`, as navsim writes for a camera without an
    image, so every `data_path` a frame lists has its JPEG."""
    return {
        name: {
            "data_path": f"{log_name}/{name}/{frame_token}.jpg",
            "sensor2lidar_rotation": rigs[name].sensor2lidar_rotation.copy(),
            "sensor2lidar_translation": rigs[name].sensor2lidar_translation.copy(),
            "cam_intrinsic": rigs[name].intrinsic.copy(),
            "distortion": rigs[name].distortion.copy(),
        }
        if name in rigs
        else {}
        for name in CAMERA_NAMES
    }


def can_bus(pose: np.ndarray, dynamic: list[float], yaw_rate: float) -> list[float]:
    """nuScenes-style CAN bus (18 floats): position (3), rotation quaternion (4), acceleration
    (3), angular rate (3), velocity (3), two zeros."""
    q = yaw_quaternion(float(pose[2]))
    values = [
        pose[0],
        pose[1],
        0.0,
        *q,
        dynamic[2],
        dynamic[3],
        0.0,
        0.0,
        0.0,
        yaw_rate,
        dynamic[0],
        dynamic[1],
        0.0,
        0.0,
        0.0,
    ]
    return [float(v) for v in values]


def ego_dynamics(record: SimRecord, step: int) -> tuple[list[float], float]:
    """[vx, vy, ax, ay] in the ego frame (rear axle: vy = 0, ay = v * yaw rate), yaw rate."""
    yaw = np.unwrap(record.ego_pose[:, 2])
    lo, hi = max(step - 1, 0), min(step + 1, len(yaw) - 1)
    yaw_rate = float((yaw[hi] - yaw[lo]) / ((hi - lo) * 0.1)) if hi > lo else 0.0
    v = float(record.ego_speed[step])
    return [v, 0.0, float(record.ego_accel[step]), v * yaw_rate], yaw_rate


def log_frames(
    record: SimRecord,
    network: RoadNetwork,
    ident: LogIdentity,
    rigs: dict[str, CameraRig],
) -> list[dict[str, Any]]:
    """The OpenScene frame dicts of a log (sensor files are written separately)."""
    n = len(record.snapshots)
    tokens = [token(ident.seed, ident.log_name, f) for f in range(n)]
    return [
        {
            **_frame_ids(ident, tokens, f),
            **_frame_state(record, network, ident, rigs, tokens[f], f),
        }
        for f in range(n)
    ]


def _frame_ids(ident: LogIdentity, tokens: list[str], f: int) -> dict[str, Any]:
    """Tokens, links and names of frame f."""
    log_token, scene_token = token(ident.log_name, "log"), token(ident.log_name, "scene")
    return {
        "token": tokens[f],
        "frame_idx": f,
        "timestamp": START_TIMESTAMP_US + ident.index * 10**9 + f * FRAME_INTERVAL_US,
        "log_name": ident.log_name,
        "log_token": log_token,
        "scene_name": f"{ident.log_name}-scene",
        "scene_token": scene_token,
        "map_location": ident.map_location,
        "vehicle_name": "synthetic-pacifica",
        "sample_prev": tokens[f - 1] if f > 0 else None,
        "sample_next": tokens[f + 1] if f + 1 < len(tokens) else None,
    }


def _frame_state(
    record: SimRecord,
    network: RoadNetwork,
    ident: LogIdentity,
    rigs: dict[str, CameraRig],
    frame_token: str,
    f: int,
) -> dict[str, Any]:
    """Route, lights, poses, dynamics, sensors and annotations of frame f."""
    step = f * STEPS_PER_FRAME
    pose = record.ego_pose[step]
    dynamic, yaw_rate = ego_dynamics(record, step)
    ego2global = _se3(pose[0], pose[1], pose[2])
    lidar2global = ego2global @ LIDAR2EGO
    snap = record.snapshots[f]
    return {
        "roadblock_ids": route_roadblocks(record, step),
        # nuPlan `TrafficLightStatusData.lane_connector_id` is an int (navsim_scenario.py passes
        # it through; PDM's observation takes str() of it).
        "traffic_lights": [(int(c), bool(red)) for c, red in snap.lights],
        "ego2global_translation": ego2global[:3, 3].copy(),
        "ego2global_rotation": yaw_quaternion(float(pose[2])),
        "ego2global": ego2global,
        "lidar2ego_translation": LIDAR2EGO[:3, 3].copy(),
        "lidar2ego_rotation": _quaternion_of(LIDAR2EGO),
        "lidar2ego": LIDAR2EGO.copy(),
        "lidar2global_translation": lidar2global[:3, 3].copy(),
        "lidar2global_rotation": _quaternion_of(lidar2global),
        "lidar2global": lidar2global,
        "ego_dynamic_state": dynamic,
        "driving_command": driving_command(record.ego_chain[f], network, pose),
        "can_bus": can_bus(pose, dynamic, yaw_rate),
        # Always a path: navsim's Scene.from_scene_dict_list calls Path() on it. A world made
        # with --no-lidar holds empty (0-point) clouds there.
        "lidar_path": f"{ident.log_name}/MergedPointCloud/{frame_token}.pcd",
        "cams": camera_entries(ident.log_name, frame_token, rigs),
        "anns": annotations(snap, pose, frame_token, ident.log_name),
        "occ_gt_final_path": None,
        "flow_gt_final_path": None,
    }
