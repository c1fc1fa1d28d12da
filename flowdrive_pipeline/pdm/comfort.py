"""History comfort (HC) and two-frame extended comfort (EC).

navsim `scoring/pdm_comfort_metrics.py` (v2.2): Savitzky-Golay derivatives (scipy.signal),
nuPlan bounds (`ego_*_statistics.yaml`), reference navsim_v2_metrics.md §1.3.8-§1.3.9.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from flowdrive_pipeline.geometry import PACIFICA
from flowdrive_pipeline.pdm.simulation import (
    ACC_X,
    ACC_Y,
    ANG_ACC,
    ANG_VEL,
    DT,
    HEADING,
    STATE_SIZE,
)

# nuPlan comfort bounds (strict min < v < max)
MAX_ABS_MAG_JERK = 8.37
MAX_ABS_LAT_ACCEL = 4.89
MAX_LON_ACCEL, MIN_LON_ACCEL = 2.40, -4.05
MAX_ABS_YAW_ACCEL = 1.93
MAX_ABS_LON_JERK = 4.13
MAX_ABS_YAW_RATE = 0.95
# EC thresholds on the RMS of the per-time difference
EC_ACCEL, EC_JERK, EC_YAW_RATE, EC_YAW_ACCEL = 0.7, 0.5, 0.1, 0.1
EC_OVERLAP = 5  # round(0.5 s / 0.1 s)


@lru_cache(maxsize=64)
def _savgol_matrix(n: int, window: int, poly: int, deriv: int) -> np.ndarray:
    """savgol_filter (mode "interp") is linear in y: its (n, n) operator, applied as y @ M.
    scipy is imported here, not with the module: the scorer's importers (`flowdrive status`
    through metrics.stage) stay light."""
    from scipy.signal import savgol_filter

    return savgol_filter(
        np.eye(n), window_length=window, polyorder=poly, deriv=deriv, delta=DT, axis=-1
    )


def _savgol(y: np.ndarray, window: int, poly: int, deriv: int = 0) -> np.ndarray:
    n = y.shape[-1]
    return y @ _savgol_matrix(n, min(window, n), poly, deriv)


def _acceleration(states: np.ndarray, coordinate: str) -> np.ndarray:
    """_extract_ego_acceleration: x/y at the box centre (nuPlan get_acceleration_shifted with
    displacement (rear_axle_to_center, 0)), magnitude at the rear axle; window 8, poly 2."""
    if coordinate == "magnitude":
        acc = np.hypot(states[..., ACC_X], states[..., ACC_Y])
    elif coordinate == "x":
        d = PACIFICA.rear_axle_to_center
        acc = states[..., ACC_X] + d * states[..., ANG_VEL] ** 2 + d * states[..., ANG_ACC]
    else:
        acc = states[..., ACC_Y]
    return np.round(_savgol(acc, 8, 2), 8)


def _jerk(states: np.ndarray, coordinate: str) -> np.ndarray:
    return np.round(_savgol(_acceleration(states, coordinate), 15, 2, deriv=1), 8)


def _unwrap(headings: np.ndarray) -> np.ndarray:
    """_phase_unwrap: successive differences brought into [-pi, pi]."""
    adjust = np.zeros_like(headings)
    adjust[..., 1:] = np.cumsum(np.round(np.diff(headings, axis=-1) / (2 * np.pi)), axis=-1)
    return headings - 2 * np.pi * adjust


def _yaw_derivative(states: np.ndarray, deriv: int, poly: int) -> np.ndarray:
    # _extract_ego_yaw_rate never passes its window on: the default window 5 applies.
    return np.round(_savgol(_unwrap(states[..., HEADING]), 5, poly, deriv=deriv), 8)


def _within(values: np.ndarray, low: float, high: float) -> np.ndarray:
    return ((values > low) & (values < high)).all(-1)


def ego_is_comfortable(states: np.ndarray) -> np.ndarray:
    """(..., T, 11) states on a uniform 0.1 s axis -> (...) all six nuPlan comfort checks hold."""
    ok = _within(_acceleration(states, "x"), MIN_LON_ACCEL, MAX_LON_ACCEL)
    ok &= _within(_acceleration(states, "y"), -MAX_ABS_LAT_ACCEL, MAX_ABS_LAT_ACCEL)
    ok &= _within(_jerk(states, "magnitude"), -MAX_ABS_MAG_JERK, MAX_ABS_MAG_JERK)
    ok &= _within(_jerk(states, "x"), -MAX_ABS_LON_JERK, MAX_ABS_LON_JERK)
    ok &= _within(_yaw_derivative(states, 2, 3), -MAX_ABS_YAW_ACCEL, MAX_ABS_YAW_ACCEL)
    ok &= _within(_yaw_derivative(states, 1, 2), -MAX_ABS_YAW_RATE, MAX_ABS_YAW_RATE)
    return ok


def history_states(past: np.ndarray) -> np.ndarray:
    """(4, 7) logged states at -1.5..0 s -> (14, 11) at -1.5..-0.2 s (pdm_scorer.py
    _calculate_history_comfort: arange(start, end, 0.1 s) drops the end, then [:-1])."""
    knots = np.arange(len(past)) * 0.5
    times = np.arange(14) * DT  # 0.0 .. 1.3 s after the first state
    out = np.zeros((len(times), STATE_SIZE))
    unwrapped = past.copy()
    unwrapped[:, 2] = np.unwrap(past[:, 2])
    for k in range(7):
        out[:, k] = np.interp(times, knots, unwrapped[:, k])
    return out


def history_states_many(pasts: np.ndarray) -> np.ndarray:
    """history_states of S pasts (S, 4, 7) at once -> (S, 14, 11), with np.interp's arithmetic
    on the shared time grid (numpy arr_interp: a knot's value where a time meets the knot, else
    slope_j * (t - knot_j) + value_j, slope_j = (value_j+1 - value_j) / (knot_j+1 - knot_j))."""
    knots = np.arange(pasts.shape[1]) * 0.5
    times = np.arange(14) * DT  # 0.0 .. 1.3 s after the first state, all before the last knot
    j = np.searchsorted(knots, times, side="right") - 1  # (14,) knot_j <= t < knot_j+1
    values = pasts.copy()
    values[:, :, 2] = np.unwrap(pasts[:, :, 2], axis=1)
    slopes = (values[:, 1:] - values[:, :-1]) / (knots[1:] - knots[:-1])[:, None]  # (S, 3, 7)
    between = slopes[:, j] * (times - knots[j])[:, None] + values[:, j]  # (S, 14, 7)
    out = np.zeros((len(pasts), len(times), STATE_SIZE))
    out[..., :7] = np.where((knots[j] == times)[:, None], values[:, j], between)
    return out


def history_comfort(states: np.ndarray, past: np.ndarray | None) -> np.ndarray:
    """(B, 41, 11) simulated states; HC = 1 without a past trajectory. The 14 history states are
    prepended on one uniform 0.1 s axis (navsim's -0.2 -> 0.0 s gap is treated as 0.1 s)."""
    if past is None:
        return np.ones(states.shape[0])
    hist = history_states(past)
    padded = np.concatenate([np.broadcast_to(hist, (states.shape[0],) + hist.shape), states], 1)
    return ego_is_comfortable(padded).astype(np.float64)


def history_comfort_scenes(states: np.ndarray, pasts: list[np.ndarray | None]) -> np.ndarray:
    """HC (S, R) of S scenes' (S, R, 41, 11) states, each against its own past (None: HC 1).
    The same arithmetic as history_comfort per scene: the Savitzky-Golay products are stacked
    per scene, (R, n) @ M each, which is the product numpy computes for the scene alone."""
    hc = np.ones(states.shape[:2])
    with_past = [s for s, past in enumerate(pasts) if past is not None]
    if not with_past:
        return hc
    hist = history_states_many(np.stack([pasts[s] for s in with_past]))  # (S', 14, 11)
    hist = np.broadcast_to(hist[:, None], (len(with_past), states.shape[1], *hist.shape[1:]))
    padded = np.concatenate([hist, states[with_past]], 2)  # (S', R, 55, 11)
    hc[with_past] = ego_is_comfortable(padded)
    return hc


def _ec_features(states: np.ndarray) -> tuple[np.ndarray, ...]:
    return (
        _acceleration(states, "magnitude"),
        _jerk(states, "magnitude"),
        _yaw_derivative(states, 1, 2),
        _yaw_derivative(states, 2, 2),
    )


EC_TERMS = ("acceleration", "jerk", "yaw_rate", "yaw_acceleration")
EC_LIMITS = np.array([EC_ACCEL, EC_JERK, EC_YAW_RATE, EC_YAW_ACCEL])  # per EC_TERMS


def extended_comfort_terms(current: np.ndarray, previous: np.ndarray) -> np.ndarray:
    """(..., 41, 11) current-frame and previous-frame (0.5 s earlier) simulated states ->
    (..., 4) RMS of the per-time difference of each EC_TERMS feature.

    scene_aggregator.py::_compute_two_frame_comfort compares current[:-5] with previous[5:]
    (36 states at the same absolute times).
    """
    cur = _ec_features(current[..., :-EC_OVERLAP, :])
    prev = _ec_features(previous[..., EC_OVERLAP:, :])
    return np.stack([np.sqrt(np.mean((a - b) ** 2, axis=-1))
                     for a, b in zip(cur, prev, strict=True)], axis=-1)  # fmt: skip


def two_frame_extended_comfort(current: np.ndarray, previous: np.ndarray) -> np.ndarray:
    """(..., 41, 11) current-frame and previous-frame simulated states -> (...) EC (leading
    axes: proposals, or scenes x proposals, each row's arithmetic unchanged):
    ego_is_two_frame_extended_comfort holds when every term's RMS is within its limit."""
    return (extended_comfort_terms(current, previous) <= EC_LIMITS).all(-1).astype(np.float64)
