"""HC and EC signal processing (pdm_comfort_metrics.py)."""

from __future__ import annotations

import numpy as np
from scipy.signal import savgol_filter

from flowdrive_pipeline.geometry import local_to_global
from flowdrive_pipeline.pdm.comfort import (
    EC_LIMITS,
    EC_TERMS,
    _savgol,
    extended_comfort_terms,
    history_states,
    history_states_many,
    two_frame_extended_comfort,
)
from flowdrive_pipeline.pdm.simulation import HEADING, simulate_trajectories
from tests.worlds.straight_road import constant_velocity_poses


def test_savgol_operator_equals_scipy() -> None:
    y = np.random.default_rng(0).normal(size=(3, 55))
    for window, poly, deriv in ((8, 2, 0), (15, 2, 1), (5, 3, 2)):
        expected = savgol_filter(y, window, poly, deriv=deriv, delta=0.1, axis=-1)
        np.testing.assert_allclose(_savgol(y, window, poly, deriv), expected, atol=1e-10)


def test_history_is_14_states_at_10hz() -> None:
    past = np.zeros((4, 7))
    past[:, 0] = [-15.0, -10.0, -5.0, 0.0]
    hist = history_states(past)
    assert hist.shape == (14, 11)
    np.testing.assert_allclose(hist[:, 0], -15.0 + np.arange(14), atol=1e-9)


def test_history_states_many_has_np_interps_bits() -> None:
    rng = np.random.default_rng(0)
    pasts = rng.normal(size=(2000, 4, 7)) * rng.choice([1e-3, 1.0, 30.0, 1e4], (2000, 1, 7))
    pasts[:, :, 2] = rng.uniform(-np.pi, np.pi, (2000, 4))  # headings that wrap
    pasts[::7, 1] = pasts[::7, 0]  # repeated values: zero slopes
    many = history_states_many(pasts)
    one = np.stack([history_states(p) for p in pasts])
    assert many.tobytes() == one.tobytes()


def _next_frame_state(states: np.ndarray) -> np.ndarray:
    s = states[0, 5]
    return np.array([s[0], s[1], s[2], s[3], 0.0, s[5], 0.0])


def test_extended_comfort_consistent_vs_jumping_plans() -> None:
    ego = np.array([0.0, 0.0, 0.0, 10.0, 0.0, 0.0, 0.0])
    previous = simulate_trajectories(constant_velocity_poses(10.0)[None], ego)
    nxt = _next_frame_state(previous)
    consistent = simulate_trajectories(constant_velocity_poses(10.0)[None], nxt)
    t = np.arange(1, 9) * 0.5
    swerve = np.stack([10 * t, 2.0 * np.sin(t * 2.5), np.zeros(8)], 1)
    jumping = simulate_trajectories(swerve[None], nxt)
    assert two_frame_extended_comfort(consistent, previous)[0] == 1.0
    assert two_frame_extended_comfort(jumping, previous)[0] == 0.0


def test_extended_comfort_uses_the_overlapping_36_states() -> None:
    ego = np.array([0.0, 0.0, 0.0, 10.0, 0.0, 0.0, 0.0])
    previous = simulate_trajectories(constant_velocity_poses(10.0)[None], ego)
    shifted = previous.copy()
    shifted[:, -5:, 2] += 0.5  # differences outside the overlap window are ignored
    moved = np.concatenate([previous[:, 5:], shifted[:, -5:]], 1)
    assert two_frame_extended_comfort(moved, previous)[0] == 1.0
    assert local_to_global(np.zeros(3), ego[:3]).shape == (3,)


def test_extended_comfort_terms_name_the_feature_that_differs() -> None:
    """A plan turning at 0.2 rad/s more than the previous frame's, the same otherwise: only the
    yaw-rate term moves, by exactly 0.2 (Savitzky-Golay fits a line exactly), above its 0.1."""
    ego = np.array([0.0, 0.0, 0.0, 10.0, 0.0, 0.0, 0.0])
    previous = simulate_trajectories(constant_velocity_poses(10.0)[None], ego)
    same = np.concatenate([previous[:, 5:], previous[:, -5:]], 1)  # the overlap unchanged
    turning = same.copy()
    turning[..., HEADING] += 0.2 * np.arange(turning.shape[1]) * 0.1
    assert EC_TERMS[2] == "yaw_rate"
    assert np.array_equal(extended_comfort_terms(same, previous), np.zeros((1, 4)))
    terms = extended_comfort_terms(turning, previous)[0]
    assert np.allclose(terms, [0.0, 0.0, 0.2, 0.0], atol=1e-6)
    assert terms[2] > EC_LIMITS[2]
    assert two_frame_extended_comfort(turning, previous)[0] == 0.0
