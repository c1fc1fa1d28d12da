"""Sensor rigs of the synthetic car: 8 nuPlan-like pinhole cameras and a roof LiDAR.

Frames (NAVSIM / OpenScene `cams` entries, reference navsim_v2_metrics.md §4.1):
- camera: x right, y down, z forward (OpenCV);
- LiDAR: x forward, y left, z up; `sensor2lidar_*` maps camera coordinates into it;
- ego: rear axle on the ground, x forward, y left, z up; `LIDAR2EGO` maps LiDAR into ego.

Field of view. All cameras share one intrinsic model (nuPlan's are near-identical). At the
inferred native 1920×1080 (§4.2) the focal length is 1420 px, a 68° horizontal FOV. With the
side cameras yawed ±55°, TransFuser's crop `l0[28:-28, 416:-416] | f0[28:-28] | r0[28:-28,
416:-416]` (§6) is then a seamless panorama: F0 covers ±atan(960/1420) = ±34.1° and the central
1088 px of L0 start at 55 − atan(544/1420) = 34.0°, so the 4:1 strip spans about ±76°; the
uncropped F0 / L0 images overlap by about 13° as nuPlan's do. Every number scales with the
resolution (focal length and principal point proportional to width and height).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flowdrive_pipeline.navsim.scene import CAMERA_NAMES

NATIVE_WIDTH, NATIVE_HEIGHT = 1920, 1080
NATIVE_FOCAL_PX = 1420.0  # at 1920×1080: see the module docstring

# LiDAR on the roof, 1.0 m ahead of the rear axle, 1.95 m above the ground (Pacifica roof 1.78 m).
LIDAR_HEIGHT = 1.95
LIDAR2EGO: np.ndarray = np.array(
    [
        [1.0, 0.0, 0.0, 1.0],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, LIDAR_HEIGHT],
        [0.0, 0.0, 0.0, 1.0],
    ]
)

# name -> (yaw in the LiDAR frame in degrees, counter-clockwise from forward; mount position
# (x, y, z) in the LiDAR frame). Cameras sit 1.6 m above the ground (0.35 m below the LiDAR).
CAMERA_MOUNTS: dict[str, tuple[float, tuple[float, float, float]]] = {
    "CAM_F0": (0.0, (1.0, 0.0, -0.35)),
    "CAM_L0": (55.0, (0.9, 0.5, -0.35)),
    "CAM_L1": (110.0, (0.0, 0.95, -0.35)),
    "CAM_L2": (145.0, (-1.5, 0.9, -0.35)),
    "CAM_R0": (-55.0, (0.9, -0.5, -0.35)),
    "CAM_R1": (-110.0, (0.0, -0.95, -0.35)),
    "CAM_R2": (-145.0, (-1.5, -0.9, -0.35)),
    "CAM_B0": (180.0, (-2.0, 0.0, -0.35)),
}

# Camera axes (x right, y down, z forward) in a forward-looking LiDAR frame: columns are the
# camera's x, y, z expressed in LiDAR coordinates (-y, -z, x).
_CAMERA_AXES_FORWARD = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


@dataclass(frozen=True)
class CameraRig:
    """One pinhole camera: image size, intrinsics and its pose in the LiDAR frame."""

    name: str
    width: int
    height: int
    intrinsic: np.ndarray  # (3, 3) pixels
    sensor2lidar_rotation: np.ndarray  # (3, 3) camera -> LiDAR
    sensor2lidar_translation: np.ndarray  # (3,) camera origin in the LiDAR frame
    distortion: np.ndarray  # (5,) OpenCV k1, k2, p1, p2, k3 (zero: ideal pinhole)

    @property
    def sensor2lidar(self) -> np.ndarray:
        """(4, 4) homogeneous camera -> LiDAR transform."""
        out = np.eye(4)
        out[:3, :3] = self.sensor2lidar_rotation
        out[:3, 3] = self.sensor2lidar_translation
        return out

    @property
    def sensor2ego(self) -> np.ndarray:
        """(4, 4) homogeneous camera -> ego transform."""
        return LIDAR2EGO @ self.sensor2lidar


def yaw_rotation(yaw: float) -> np.ndarray:
    """(3, 3) rotation about z by `yaw` radians."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def pinhole_intrinsic(width: int, height: int) -> np.ndarray:
    """(3, 3) intrinsic matrix scaled from the native 1920×1080 model, principal point centred."""
    fx = NATIVE_FOCAL_PX * width / NATIVE_WIDTH
    fy = NATIVE_FOCAL_PX * height / NATIVE_HEIGHT
    return np.array([[fx, 0.0, width / 2.0], [0.0, fy, height / 2.0], [0.0, 0.0, 1.0]])


def rendered_camera_rigs(width: int, height: int, cameras: tuple[str, ...]) -> dict[str, CameraRig]:
    """The rigs of the cameras a world renders (the others are listed in a frame as `{}`)."""
    rigs = default_camera_rigs(width, height)
    return {name: rig for name, rig in rigs.items() if name in cameras}


def default_camera_rigs(width: int, height: int) -> dict[str, CameraRig]:
    """All 8 NAVSIM cameras at `width`×`height`, in `CAMERA_NAMES` order."""
    if width <= 0 or height <= 0:
        raise ValueError(f"camera resolution must be positive, got {width}x{height}")
    intrinsic = pinhole_intrinsic(width, height)
    rigs = {}
    for name in CAMERA_NAMES:
        yaw_deg, position = CAMERA_MOUNTS[name]
        rigs[name] = CameraRig(
            name=name,
            width=width,
            height=height,
            intrinsic=intrinsic.copy(),
            sensor2lidar_rotation=yaw_rotation(np.deg2rad(yaw_deg)) @ _CAMERA_AXES_FORWARD,
            sensor2lidar_translation=np.array(position, dtype=np.float64),
            distortion=np.zeros(5),
        )
    return rigs
