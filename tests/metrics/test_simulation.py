"""LQR tracker + kinematic bicycle sanity (navsim_v2_metrics.md §2)."""

from __future__ import annotations

import numpy as np

from flowdrive_pipeline.geometry import global_to_local
from flowdrive_pipeline.metrics.simulation import VEL_X, interpolate_poses, simulate_trajectories
from tests.worlds.straight_road import constant_velocity_poses

EGO = np.array([100.0, 50.0, 0.3, 10.0, 0.0, 0.0, 0.0])


def test_interpolation_prepends_the_start_and_hits_the_poses() -> None:
    poses = constant_velocity_poses(10.0)[None]
    ref = interpolate_poses(poses, EGO[:3])
    assert ref.shape == (1, 41, 3)
    local = global_to_local(ref[0], EGO[:3])
    np.testing.assert_allclose(local[::5, 0], np.arange(9) * 5.0, atol=1e-9)
    np.testing.assert_allclose(local[1, 0], 1.0, atol=1e-9)  # linear between 0 and 0.5 s


def test_tracks_a_straight_constant_speed_trajectory() -> None:
    states = simulate_trajectories(constant_velocity_poses(10.0)[None], EGO)
    local = global_to_local(states[0, :, :3], EGO[:3])
    assert states.shape == (1, 41, 11)
    np.testing.assert_allclose(local[:, 0], np.arange(41) * 1.0, atol=1e-6)
    assert np.abs(local[:, 1]).max() < 1e-6
    np.testing.assert_allclose(states[0, :, VEL_X], 10.0, atol=1e-6)


def test_lane_change_lags_and_braking_overshoots() -> None:
    t = np.arange(1, 9) * 0.5
    y = 3.5 * (1 - np.cos(np.pi * np.clip(t / 3, 0, 1))) / 2
    dy = 3.5 * np.pi / 6 * np.sin(np.pi * np.clip(t / 3, 0, 1)) * (t < 3)
    lane_change = np.stack([10 * t, y, np.arctan2(dy, 10)], 1)
    x_stop = np.where(t < 2.0, 10 * t - 2.5 * t**2, 10.0)  # 5 m/s^2 to a stop at 10 m
    stop = np.stack([x_stop, np.zeros(8), np.zeros(8)], 1)
    states = simulate_trajectories(np.stack([lane_change, stop]), EGO)
    local = global_to_local(states[:, :, :3], EGO[:3])
    assert local[0, 15, 1] < 1.75  # lags the commanded 1.75 m at 1.5 s
    assert 3.5 < local[0, :, 1].max() < 4.5  # then overshoots the 3.5 m lane change (§8)
    assert 10.5 < local[1, -1, 0] < 14.0  # and stops past the commanded stop (§8)
    assert np.all(np.diff(local[1, :, 0]) >= -1e-9)


def test_batch_rows_are_independent() -> None:
    poses = np.stack([constant_velocity_poses(v) for v in (5.0, 10.0, 15.0)])
    batch = simulate_trajectories(poses, EGO)
    alone = simulate_trajectories(poses[1:2], EGO)
    np.testing.assert_allclose(batch[1], alone[0], atol=1e-9)
