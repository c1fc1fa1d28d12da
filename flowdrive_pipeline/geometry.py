"""SE(2) frames and the ego footprint, vectorised over any leading dimensions.

Conventions (NAVSIM): global map frame; ego frame at the rear axle, x forward, y left, heading
counter-clockwise. Poses are (..., 3) arrays of (x, y, heading).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class VehicleParameters:
    """nuPlan `get_pacifica_parameters()` (common/actor_state/vehicle_parameters.py)."""

    width: float = 1.1485 * 2.0
    front_length: float = 4.049
    rear_length: float = 1.127
    wheel_base: float = 3.089
    cog_position_from_rear_axle: float = 1.67
    height: float = 1.777

    @property
    def length(self) -> float:
        return self.front_length + self.rear_length

    @property
    def rear_axle_to_center(self) -> float:
        """Distance from the rear axle forward to the box centre (1.461 m for the Pacifica)."""
        return self.length / 2.0 - self.rear_length


PACIFICA = VehicleParameters()


def normalize_angle(angle: np.ndarray | float) -> np.ndarray:
    """Wrap to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def rotation(heading: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 2, 2) for headings (...)."""
    c, s = np.cos(heading), np.sin(heading)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def local_to_global(local: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Poses or points given in the frame of `origin` (3,) -> global.

    `local` is (..., 2) points or (..., 3) poses.
    """
    xy = local[..., :2] @ rotation(origin[2]).T + origin[:2]
    if local.shape[-1] == 2:
        return xy
    return np.concatenate([xy, normalize_angle(local[..., 2:3] + origin[2])], -1)


def global_to_local(glob: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Global points (..., 2) or poses (..., 3) -> the frame of `origin` (3,)."""
    xy = (glob[..., :2] - origin[:2]) @ rotation(origin[2])
    if glob.shape[-1] == 2:
        return xy
    return np.concatenate([xy, normalize_angle(glob[..., 2:3] - origin[2])], -1)


def box_corners(
    center_poses: np.ndarray, length: np.ndarray | float, width: np.ndarray | float
) -> np.ndarray:
    """Corners (..., 4, 2) of oriented boxes, order FL, RL, RR, FR (nuPlan `BBCoordsIndex`)."""
    half_l = np.asarray(length)[..., None] / 2.0
    half_w = np.asarray(width)[..., None] / 2.0
    signs_l = np.array([1.0, -1.0, -1.0, 1.0])
    signs_w = np.array([1.0, 1.0, -1.0, -1.0])
    local = np.stack(np.broadcast_arrays(signs_l * half_l, signs_w * half_w), -1)  # (..., 4, 2)
    rot = rotation(center_poses[..., 2])  # (..., 2, 2)
    return np.einsum("...ij,...kj->...ki", rot, local) + center_poses[..., None, :2]


def rear_axle_to_center(poses: np.ndarray, vehicle: VehicleParameters = PACIFICA) -> np.ndarray:
    """Rear-axle poses (..., 3) -> box-centre poses (..., 3)."""
    offset = vehicle.rear_axle_to_center
    out = poses.copy()
    out[..., 0] += offset * np.cos(poses[..., 2])
    out[..., 1] += offset * np.sin(poses[..., 2])
    return out


def ego_corners(rear_axle_poses: np.ndarray, vehicle: VehicleParameters = PACIFICA) -> np.ndarray:
    """Footprint corners (..., 4, 2) of the ego at rear-axle poses (..., 3)."""
    return box_corners(rear_axle_to_center(rear_axle_poses, vehicle), vehicle.length, vehicle.width)


def quaternion_yaw(q: np.ndarray) -> float:
    """Yaw of a (w, x, y, z) quaternion, as pyquaternion's `yaw_pitch_roll[0]`."""
    w, x, y, z = (float(v) for v in q)
    return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def yaw_quaternion(yaw: float) -> np.ndarray:
    """(w, x, y, z) quaternion of a rotation by `yaw` about z."""
    return np.array([np.cos(yaw / 2.0), 0.0, 0.0, np.sin(yaw / 2.0)])
