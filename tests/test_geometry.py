from __future__ import annotations

import numpy as np

from flowdrive_pipeline.geometry import (
    PACIFICA,
    box_corners,
    ego_corners,
    global_to_local,
    local_to_global,
    normalize_angle,
    quaternion_yaw,
    yaw_quaternion,
)


def test_frames_round_trip() -> None:
    origin = np.array([10.0, -5.0, np.pi / 2])
    local = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, np.pi / 4]])
    glob = local_to_global(local, origin)
    # 1 m forward of an ego heading north is 1 m north
    np.testing.assert_allclose(glob[0], [10.0, -4.0, np.pi / 2], atol=1e-12)
    np.testing.assert_allclose(glob[1, :2], [8.0, -5.0], atol=1e-12)  # 2 m left of north = west
    np.testing.assert_allclose(global_to_local(glob, origin), local, atol=1e-12)


def test_pacifica_footprint() -> None:
    assert np.isclose(PACIFICA.length, 5.176) and np.isclose(PACIFICA.rear_axle_to_center, 1.461)
    corners = ego_corners(np.array([0.0, 0.0, 0.0]))
    np.testing.assert_allclose(corners[0], [4.049, 1.1485])  # front left
    np.testing.assert_allclose(corners[2], [-1.127, -1.1485])  # rear right


def test_box_corners_vectorised() -> None:
    poses = np.zeros((2, 3, 3))
    poses[..., 2] = np.pi / 2
    corners = box_corners(poses, 4.0, 2.0)
    assert corners.shape == (2, 3, 4, 2)
    np.testing.assert_allclose(corners[0, 0, 0], [-1.0, 2.0], atol=1e-12)


def test_angles_and_quaternions() -> None:
    assert np.isclose(normalize_angle(3 * np.pi), -np.pi)
    for yaw in (-2.0, 0.3, 3.0):
        assert np.isclose(quaternion_yaw(yaw_quaternion(yaw)), yaw)
