"""The in-memory scene model read from OpenScene / NAVSIM log pickles.

This is the contract between the reader (`navsim/logs.py`) and every later stage. Field meanings
follow navsim `common/dataclasses.py` and the OpenScene key list (reference
navsim_v2_metrics.md §4.1). Arrays are float64 unless stated.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely

from flowdrive_pipeline.geometry import box_corners, global_to_local

CAMERA_NAMES: tuple[str, ...] = (
    "CAM_F0",
    "CAM_L0",
    "CAM_L1",
    "CAM_L2",
    "CAM_R0",
    "CAM_R1",
    "CAM_R2",
    "CAM_B0",
)
# navsim `SceneFilter` defaults (common/dataclasses.py): 4 history frames incl. current, 10 future.
NUM_HISTORY_FRAMES = 4
NUM_FUTURE_FRAMES = 10
FRAME_INTERVAL_S = 0.5  # logs are 2 Hz

# nuPlan location names navsim accepts (`las_vegas` is an alias of `us-nv-las-vegas-strip`).
MAP_LOCATIONS: tuple[str, ...] = (
    "sg-one-north",
    "us-ma-boston",
    "us-nv-las-vegas-strip",
    "us-pa-pittsburgh-hazelwood",
)
MAP_ALIASES = {"las_vegas": "us-nv-las-vegas-strip"}

# `gt_names` values (navsim_scenario_utils.py::tracked_object_types).
AGENT_NAMES = frozenset({"vehicle", "pedestrian", "bicycle", "ego"})
STATIC_NAMES = frozenset({"traffic_cone", "barrier", "czone_sign", "generic_object"})


@dataclass(frozen=True)
class EgoStatus:
    pose: np.ndarray  # (3,) global rear-axle x, y, heading
    velocity: np.ndarray  # (2,) vx, vy in the ego frame (m/s)
    acceleration: np.ndarray  # (2,) ax, ay in the ego frame (m/s^2)
    driving_command: np.ndarray  # (4,) one-hot: left, forward, right, unknown


@dataclass(frozen=True)
class Annotations:
    boxes: np.ndarray  # (N, 7) x, y, z, length, width, height, yaw in the frame's ego frame
    names: tuple[str, ...]  # (N,) gt_names
    velocity_3d: np.ndarray  # (N, 3) in the ego frame
    track_tokens: tuple[str, ...]  # (N,)
    instance_tokens: tuple[str, ...] = ()

    @classmethod
    def empty(cls) -> Annotations:
        return cls(np.zeros((0, 7)), (), np.zeros((0, 3)), ())

    def overlapping(self, name_a: str, name_b: str) -> np.ndarray:
        """(M, 2) index pairs (a box named `name_a`, a box named `name_b`) whose footprints
        intersect, e.g. a pedestrian inside a vehicle."""
        names = np.array(self.names)
        a, b = np.flatnonzero(names == name_a), np.flatnonzero(names == name_b)
        if not len(a) or not len(b):
            return np.zeros((0, 2), dtype=np.int64)
        tree = shapely.STRtree(self._footprints(b))
        hit_a, hit_b = tree.query(self._footprints(a), predicate="intersects")
        return np.stack([a[hit_a], b[hit_b]], axis=1)

    def _footprints(self, rows: np.ndarray) -> np.ndarray:
        """(K,) shapely polygons of the boxes `rows` in the frame's ego frame."""
        boxes = self.boxes[rows]
        return shapely.polygons(box_corners(boxes[:, [0, 1, 6]], boxes[:, 3], boxes[:, 4]))


@dataclass(frozen=True)
class Camera:
    data_path: str  # relative to sensor_blobs/<data_split>/
    sensor2lidar_rotation: np.ndarray  # (3, 3)
    sensor2lidar_translation: np.ndarray  # (3,)
    intrinsic: np.ndarray  # (3, 3)
    distortion: np.ndarray  # (5,)


@dataclass(frozen=True)
class Frame:
    token: str
    timestamp: int  # µs
    log_name: str
    scene_token: str
    map_name: str  # normalised nuPlan location (aliases resolved)
    roadblock_ids: tuple[int, ...]  # route roadblock (lane group) ids
    traffic_lights: tuple[tuple[int, bool], ...]  # (lane_connector_id, is_red)
    ego: EgoStatus
    annotations: Annotations
    lidar_path: str | None  # relative to sensor_blobs/<data_split>/
    cameras: dict[str, Camera] = field(default_factory=dict)
    lidar2ego: np.ndarray = field(default_factory=lambda: np.eye(4))  # (4, 4)


@dataclass(frozen=True)
class Scene:
    """A NAVSIM scene: `num_history` frames (the last is the current frame) + future frames."""

    token: str  # the current frame's token (navsim `initial_token`)
    log_name: str
    map_name: str
    data_split: str  # folder under navsim_logs/ and sensor_blobs/ (trainval, test, ...)
    frames: tuple[Frame, ...]
    num_history: int = NUM_HISTORY_FRAMES
    previous_token: str | None = None  # the frame 0.5 s earlier in the same log (for EC)

    @property
    def current(self) -> Frame:
        return self.frames[self.num_history - 1]

    @property
    def final_token(self) -> str:
        """The last frame's token (navsim pairs a synthetic scene with it)."""
        return self.frames[-1].token

    @property
    def num_future(self) -> int:
        return len(self.frames) - self.num_history

    def future_trajectory(self, num_poses: int = 8) -> np.ndarray:
        """(num_poses, 3) future rear-axle poses in the current ego frame (navsim
        `Scene.get_future_trajectory`)."""
        future = self.frames[self.num_history : self.num_history + num_poses]
        if len(future) < num_poses:
            raise ValueError(
                f"scene {self.token} has {len(future)} future frames, need {num_poses}"
            )
        poses = np.stack([f.ego.pose for f in future])
        return global_to_local(poses, self.current.ego.pose)

    def past_trajectory(self) -> np.ndarray:
        """(num_history, 3) history rear-axle poses in the current ego frame, current last."""
        poses = np.stack([f.ego.pose for f in self.frames[: self.num_history]])
        return global_to_local(poses, self.current.ego.pose)
