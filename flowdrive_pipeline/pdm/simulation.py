"""From 8 predicted poses to 41 simulated ego states: interpolation, LQR tracker, kinematic bicycle.

Re-implements navsim `evaluate/pdm_score.py::transform_trajectory` + `get_trajectory_as_array`
and `pdm_planner/simulation/{pdm_simulator,batch_lqr,batch_lqr_utils,batch_kinematic_bicycle}.py`
(reference navsim_v2_metrics.md §2), vectorised over a batch of B proposals.

State vector (navsim `StateIndex`): X, Y, HEADING, VEL_X, VEL_Y, ACC_X, ACC_Y, STEER, STEER_RATE,
ANG_VEL, ANG_ACC — rear axle, global frame, velocities/accelerations in the ego frame.
"""

from __future__ import annotations

import numpy as np

from flowdrive_pipeline.geometry import PACIFICA, normalize_angle, rotation

X, Y, HEADING, VEL_X, VEL_Y, ACC_X, ACC_Y, STEER, STEER_RATE, ANG_VEL, ANG_ACC = range(11)
STATE_SIZE = 11
DT = 0.1  # proposal_sampling interval_length (default_common.yaml)
NUM_STEPS = 40  # 4 s at 10 Hz -> 41 states
POSE_INTERVAL = 0.5  # predicted poses at 0.5 s

# BatchLQRTracker defaults (batch_lqr.py)
Q_LON, R_LON = 10.0, 1.0
Q_LAT = np.diag([1.0, 10.0, 0.0])
R_LAT = 1.0
TRACKING_HORIZON = 10
JERK_PENALTY = 1e-4
CURVATURE_RATE_PENALTY = 1e-2
INITIAL_CURVATURE_PENALTY = 1e-10
STOPPING_GAIN = 0.5
STOPPING_VELOCITY = 0.2
# BatchKinematicBicycleModel defaults (batch_kinematic_bicycle.py)
MAX_STEERING = np.pi / 3
ACCEL_TIME_CONSTANT = 0.2
STEERING_TIME_CONSTANT = 0.05


def initial_state_array(ego_state: np.ndarray) -> np.ndarray:
    """(7,) x, y, heading, vx, vy, ax, ay -> (11,) state; steering and rates 0 (navsim)."""
    state = np.zeros(STATE_SIZE)
    state[:7] = ego_state[:7]
    return state


def query_times_us(timestamp_us: int | np.ndarray, num_steps: int = NUM_STEPS) -> np.ndarray:
    """(..., num_steps + 1) int µs at which navsim samples a trajectory for scoring, for a
    timestamp or an array of them (one per scene).

    pdm_score.py::get_trajectory_as_array: `arange(0, 4.0 + 0.1, 0.1) + t0_s`, then
    `int(t * 1e6)`. With a real log timestamp (~1.6e15 µs) float seconds carry ~0.2 µs of
    rounding, so a query can land 1 µs off the 0.1 s grid; reproduced here.
    """
    t0_s = np.asarray(timestamp_us, np.int64)[..., None] * 1e-6  # nuplan TimePoint.time_s
    times_s = np.arange(0.0, num_steps * DT + DT, DT) + t0_s
    return (times_s * 1e6).astype(np.int64)  # truncates toward zero, as int()


def pose_times_us(timestamp_us: int | np.ndarray, num_poses: int, interval: float) -> np.ndarray:
    """(..., num_poses + 1) µs of the current state and the predicted poses (pdm_score.py
    transform_trajectory: nuplan _get_fixed_timesteps, `arange(0, H, dt) + dt + t0_s`, then
    `int(t * 1e6)` in _se2_vel_acc_to_ego_state)."""
    start = np.asarray(timestamp_us, np.int64)[..., None]
    steps = np.arange(0.0, num_poses * interval, interval) + interval
    steps = steps + start * 1e-6
    return np.concatenate([start, (steps * 1e6).astype(np.int64)], -1)


def interp1d_linear(knots: np.ndarray, values: np.ndarray, query: np.ndarray) -> np.ndarray:
    """scipy interp1d(kind='linear', axis=1)._call_linear: (..., K) knots, (..., B, K, C)
    values, (..., Q) query -> (..., B, Q, C), with its arithmetic (slope * (x - x_lo) + y_lo);
    leading axes: one set of knots per scene."""
    x = knots.astype(np.float64)
    q = query.astype(np.float64)
    # np.searchsorted(x, q) per scene: the number of knots below each query
    hi = np.clip((x[..., None, :] < q[..., :, None]).sum(-1), 1, x.shape[-1] - 1)  # (..., Q)
    lo = hi - 1
    x_hi, x_lo = np.take_along_axis(x, hi, -1), np.take_along_axis(x, lo, -1)  # (..., Q)
    y_hi = np.take_along_axis(values, hi[..., None, :, None], -2)  # (..., B, Q, C)
    y_lo = np.take_along_axis(values, lo[..., None, :, None], -2)
    slope = (y_hi - y_lo) / (x_hi - x_lo)[..., None, :, None]
    return slope * (q - x_lo)[..., None, :, None] + y_lo


def resample_poses(
    poses: np.ndarray, knots_us: np.ndarray, timestamp_us: int | np.ndarray
) -> np.ndarray:
    """(..., B, K, 3) global poses at knots_us (..., K) -> (..., B, 41, 3) at navsim's scoring
    times (leading axes: scenes, each with its knots and timestamp).

    nuplan InterpolatedTrajectory: x, y linear in time; heading unwrapped, linear, then
    principal_value. Query times are clipped to the trajectory's span.
    """
    query = np.clip(query_times_us(timestamp_us), knots_us[..., :1], knots_us[..., -1:])
    xy = interp1d_linear(knots_us, poses[..., :2], query)
    heading = interp1d_linear(knots_us, np.unwrap(poses[..., 2:], axis=-2), query)
    # nuplan principal_value: (angle - min) % 2pi + min, min = -pi
    heading = (heading + np.pi) % (2.0 * np.pi) - np.pi
    return np.concatenate([xy, heading], -1)


def resample_reference(poses_10hz: np.ndarray, timestamp_us: int | np.ndarray) -> np.ndarray:
    """(..., 41, 3) global poses at t0 + k * 0.1 s (the cached PDM-Closed trajectory, whose
    time points navsim steps by 100000 µs) -> (..., 1, 41, 3) at navsim's scoring sample
    times."""
    start = np.asarray(timestamp_us, np.int64)[..., None]
    knots = start + np.arange(poses_10hz.shape[-2], dtype=np.int64) * int(DT * 1e6)
    return resample_poses(poses_10hz[..., None, :, :].astype(np.float64), knots, timestamp_us)


def _ego_to_global(local: np.ndarray, ego_pose: np.ndarray) -> np.ndarray:
    """geometry.local_to_global of (..., B, P, 3) poses, each scene in its own frame (..., 3):
    per (B, P) block the same product with the rotation."""
    rotation_t = np.swapaxes(rotation(ego_pose[..., 2]), -1, -2)  # (..., 2, 2)
    xy = local[..., :2] @ rotation_t[..., None, :, :] + ego_pose[..., None, None, :2]
    heading = normalize_angle(local[..., 2:3] + ego_pose[..., None, None, 2:3])
    return np.concatenate([xy, heading], -1)


def interpolate_poses(
    local_poses: np.ndarray,
    ego_pose: np.ndarray,
    interval: float = POSE_INTERVAL,
    timestamp_us: int | np.ndarray = 0,
) -> np.ndarray:
    """(..., B, P, 3) ego-frame poses at interval..P*interval s -> (..., B, 41, 3) global poses
    at 10 Hz (leading axes: scenes, each with its ego pose (..., 3) and timestamp).

    navsim pdm_score.py: transform_trajectory prepends the current pose (t = 0), then
    get_trajectory_as_array samples nuPlan's InterpolatedTrajectory at 0..4 s (clipped to the
    last pose). Pass the scene's `timestamp_us` to reproduce navsim's µs rounding of the
    sample times (a 1 µs shift moves a pose by up to ~1e-5 m).
    """
    ego_pose = np.asarray(ego_pose, np.float64)
    num = local_poses.shape[-2]
    poses = _ego_to_global(local_poses.astype(np.float64), ego_pose)  # (..., B, P, 3)
    start = np.broadcast_to(ego_pose[..., None, None, :], (*poses.shape[:-2], 1, 3))
    poses = np.concatenate([start, poses], axis=-2)  # (..., B, P+1, 3)
    return resample_poses(poses, pose_times_us(timestamp_us, num, interval), timestamp_us)


def _banded_difference(rows: int) -> np.ndarray:
    """(rows, rows + 1) "banded difference matrix" exactly as navsim builds it.

    batch_lqr_utils.py::_make_banded_difference_matrix writes `m[:, 1:] = eye` and then
    `m[:, :-1] = -eye`; the second assignment overwrites the first on the shared columns, so
    only the last row keeps its +1. The "jerk" penalty is therefore mostly a penalty on the
    accelerations themselves; navsim's velocity fit (and so its LQR) depends on this.
    """
    m = np.zeros((rows, rows + 1))
    m[:, 1:] = np.eye(rows)
    m[:, :-1] = -np.eye(rows)
    return m


def _integration_weights(m: int, dt: float) -> np.ndarray:
    """(M, M) W with W[i, 0] = dt, W[i, j] = dt^2 for 1 <= j <= i: displacement i of a profile
    fitted as (initial value, M-1 derivatives) (batch_lqr_utils.py least-squares matrices)."""
    w = np.tril(np.full((m, m), dt**2))
    w[:, 0] = dt
    return w


def fit_velocity_curvature(poses: np.ndarray, dt: float = DT) -> tuple[np.ndarray, np.ndarray]:
    """(B, N, 3) reference poses -> velocity (B, N-1) and curvature (B, N-1) profiles.

    batch_lqr_utils.py: get_velocity_curvature_profiles_with_derivatives_from_poses. Its
    velocity matrix A stacks unit heading vectors times W, so A^T A = W^T W for every proposal
    (one shared inverse); the curvature matrix is diag(v) W, so its normal matrix is built from
    suffix sums of v^2. Both are SPD, so `solve` equals navsim's `pinv` solution.
    """
    diffs = np.diff(poses, axis=1)  # (B, M, 3)
    m = diffs.shape[1]
    w = _integration_weights(m, dt)  # (M, M)
    headings = poses[:, :-1, 2]
    along = diffs[..., 0] * np.cos(headings) + diffs[..., 1] * np.sin(headings)  # (B, M)
    R = np.block([np.zeros((m - 2, 1)), _banded_difference(m - 2)])  # (M-2, M)
    lhs = w.T @ w + JERK_PENALTY * (R.T @ R)
    sol = np.linalg.solve(lhs, (along @ w).T).T  # (B, M)
    velocity = sol[:, :1] + np.pad(np.cumsum(sol[:, 1:] * dt, axis=1), ((0, 0), (1, 0)))  # (B, M)

    dheading = normalize_angle(diffs[..., 2])  # (B, M)
    curvature = _fit_curvature(velocity, dheading, dt)
    return velocity, curvature


def _fit_curvature(velocity: np.ndarray, dheading: np.ndarray, dt: float) -> np.ndarray:
    """The curvature least squares of batch_lqr_utils.py in the curvature variables.

    navsim solves for x = (kappa_0, curvature rates) with A = diag(v dt) W; substituting
    kappa_i = kappa_0 + dt * sum_{j<=i} rate_j gives the same minimiser of
        sum_i (v_i dt kappa_i - dheading_i)^2 + p0 kappa_0^2
        + (p / dt^2) sum_i (kappa_i - kappa_{i-1})^2,
    whose normal matrix is tridiagonal: a batched Thomas sweep, O(M) per proposal.
    """
    m = velocity.shape[1]
    smooth = CURVATURE_RATE_PENALTY / dt**2
    diag = (velocity * dt) ** 2 + smooth * 2.0  # (B, M)
    diag[:, 0] += INITIAL_CURVATURE_PENALTY - smooth
    diag[:, -1] -= smooth
    rhs = velocity * dt * dheading
    off = -smooth
    c_prime = np.empty_like(diag)
    d_prime = np.empty_like(diag)
    c_prime[:, 0] = off / diag[:, 0]
    d_prime[:, 0] = rhs[:, 0] / diag[:, 0]
    for i in range(1, m):
        denom = diag[:, i] - off * c_prime[:, i - 1]
        c_prime[:, i] = off / denom
        d_prime[:, i] = (rhs[:, i] - off * d_prime[:, i - 1]) / denom
    kappa = np.empty_like(diag)
    kappa[:, -1] = d_prime[:, -1]
    for i in range(m - 2, -1, -1):
        kappa[:, i] = d_prime[:, i] - c_prime[:, i] * kappa[:, i + 1]
    return kappa


def _lateral_lqr(
    lateral: np.ndarray, velocity: np.ndarray, curvature: np.ndarray, wheel_base: float
) -> np.ndarray:
    """Steering-rate command (B,) from lateral state (B, 3) and (B, H) profiles (batch_lqr.py).

    The per-step matrices [[1, v dt, 0], [0, 1, v dt / L], [0, 0, 1]] are unit upper
    triangular, so the horizon products A, input B and affine g reduce to prefix sums over the
    horizon (`before[:, s]`: the running value before step s).
    """
    vdt = velocity * DT  # (B, H)
    k = vdt / wheel_base

    def before(x: np.ndarray) -> np.ndarray:  # exclusive prefix sums along the horizon
        return np.cumsum(x, axis=1) - x

    horizon = velocity.shape[1]
    a12_before = before(k)
    a01, a12 = vdt.sum(1), k.sum(1)
    a02 = (vdt * a12_before).sum(1)
    b2_before = np.arange(horizon) * DT  # (H,)
    b1_before = before(k * b2_before)
    b2 = horizon * DT
    b1 = (k * b2_before).sum(1)
    b0 = (vdt * b1_before).sum(1)
    g1_before = before(-vdt * curvature)
    g1 = (-vdt * curvature).sum(1)
    g0 = (vdt * g1_before).sum(1)
    e0 = lateral[:, 0] + a01 * lateral[:, 1] + a02 * lateral[:, 2] + g0
    e1 = lateral[:, 1] + a12 * lateral[:, 2] + g1
    e2 = lateral[:, 2]
    e1, e2 = np.arctan2(np.sin(e1), np.cos(e1)), np.arctan2(np.sin(e2), np.cos(e2))
    q0, q1, q2 = np.diag(Q_LAT)
    tail = b0 * q0 * e0 + b1 * q1 * e1 + b2 * q2 * e2
    return -tail / (b0 * q0 * b0 + b1 * q1 * b1 + b2 * q2 * b2 + R_LAT)


def _track(
    state: np.ndarray,
    ref: np.ndarray,
    velocity: np.ndarray,
    curvature: np.ndarray,
    step: int,
    wheel_base: float,
) -> tuple[np.ndarray, np.ndarray]:
    """BatchLQRTracker.track_trajectory at iteration `step`: (accel, steering rate) commands."""
    num = velocity.shape[1]
    ref_idx = min(step + TRACKING_HORIZON, num - 1)
    v_ref = velocity[:, ref_idx]
    curv = np.empty((state.shape[0], TRACKING_HORIZON))
    length = ref_idx - step
    curv[:, :length] = curvature[:, step:ref_idx]
    curv[:, length:] = curvature[:, ref_idx, None]
    dx, dy = state[:, X] - ref[:, step, 0], state[:, Y] - ref[:, step, 1]
    href = ref[:, step, 2]
    lateral = np.stack(
        [
            -dx * np.sin(href) + dy * np.cos(href),
            normalize_angle(state[:, HEADING] - href),
            state[:, STEER],
        ],
        -1,
    )
    v0 = state[:, VEL_X]
    stop = (v_ref <= STOPPING_VELOCITY) & (v0 <= STOPPING_VELOCITY)
    b_lon = TRACKING_HORIZON * DT
    accel = -(b_lon * Q_LON * (v0 - v_ref)) / (b_lon * Q_LON * b_lon + R_LON)
    accel[stop] = -STOPPING_GAIN * (v0[stop] - v_ref[stop])
    steer_rate = np.zeros_like(accel)
    go = ~stop
    if go.any():
        v_profile = v0[go, None] + DT * accel[go, None] * np.arange(TRACKING_HORIZON)  # (G, H)
        steer_rate[go] = _lateral_lqr(lateral[go], v_profile, curv[go], wheel_base)
    return accel, steer_rate


def _propagate(
    state: np.ndarray, accel_cmd: np.ndarray, steer_rate_cmd: np.ndarray, wheel_base: float
) -> np.ndarray:
    """BatchKinematicBicycleModel.propagate_state: first-order lag, then Euler for DT."""
    accel = state[:, ACC_X] + DT / (DT + ACCEL_TIME_CONSTANT) * (accel_cmd - state[:, ACC_X])
    ideal_steer = state[:, STEER] + DT * steer_rate_cmd
    steer = state[:, STEER] + DT / (DT + STEERING_TIME_CONSTANT) * (ideal_steer - state[:, STEER])
    steer_rate = (steer - state[:, STEER]) / DT
    v = state[:, VEL_X]
    out = state.copy()
    out[:, X] = state[:, X] + v * np.cos(state[:, HEADING]) * DT
    out[:, Y] = state[:, Y] + v * np.sin(state[:, HEADING]) * DT
    out[:, HEADING] = normalize_angle(
        state[:, HEADING] + v * np.tan(state[:, STEER]) / wheel_base * DT
    )
    out[:, VEL_X] = v + accel * DT
    out[:, VEL_Y] = 0.0
    out[:, STEER] = np.clip(state[:, STEER] + steer_rate * DT, -MAX_STEERING, MAX_STEERING)
    out[:, ANG_VEL] = out[:, VEL_X] * np.tan(out[:, STEER]) / wheel_base
    out[:, ACC_X] = accel
    out[:, ACC_Y] = 0.0
    out[:, ANG_ACC] = (out[:, ANG_VEL] - state[:, ANG_VEL]) / DT
    out[:, STEER_RATE] = steer_rate
    return out


def simulate_lqr_bicycle(
    reference: np.ndarray, initial_state: np.ndarray, wheel_base: float = PACIFICA.wheel_base
) -> np.ndarray:
    """(B, 41, 3) global reference poses + (11,) or (B, 11) initial states -> (B, 41, 11).

    pdm_simulator.py::simulate_proposals: state 0 is the initial state, then 40 tracker +
    motion-model steps of 0.1 s.
    """
    batch, num = reference.shape[:2]
    velocity, curvature = fit_velocity_curvature(reference)
    states = np.zeros((batch, num, STATE_SIZE))
    states[:, 0] = initial_state
    for step in range(1, num):
        accel, steer_rate = _track(
            states[:, step - 1], reference, velocity, curvature, step - 1, wheel_base
        )
        states[:, step] = _propagate(states[:, step - 1], accel, steer_rate, wheel_base)
    return states


def simulate_trajectories(
    local_poses: np.ndarray, ego_state: np.ndarray, timestamp_us: int = 0
) -> np.ndarray:
    """(B, 8, 3) ego-frame predicted poses + (7,) cached ego state -> (B, 41, 11) states."""
    reference = interpolate_poses(local_poses, ego_state[:3], timestamp_us=timestamp_us)
    return simulate_lqr_bicycle(reference, initial_state_array(ego_state))


def simulate_many(references: list[np.ndarray], ego_states: list[np.ndarray]) -> list[np.ndarray]:
    """One batched simulation for several scenes: global references (B_i, 41, 3) each from its
    own cached ego state (7,) -> simulated states (B_i, 41, 11) each."""
    sizes = [len(r) for r in references]
    init = np.concatenate(
        [
            np.repeat(initial_state_array(e)[None], n, 0)
            for e, n in zip(ego_states, sizes, strict=True)
        ]
    )
    states = simulate_lqr_bicycle(np.concatenate(references), init)
    return np.split(states, np.cumsum(sizes)[:-1])
