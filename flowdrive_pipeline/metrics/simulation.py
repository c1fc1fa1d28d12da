"""From 8 predicted poses to 41 simulated ego states: interpolation, LQR tracker, kinematic bicycle.

Re-implements navsim `evaluate/pdm_score.py::transform_trajectory` + `get_trajectory_as_array`
and `pdm_planner/simulation/{pdm_simulator,batch_lqr,batch_lqr_utils,batch_kinematic_bicycle}.py`
(reference navsim_v2_metrics.md §2), vectorised over a batch of B proposals.

State vector (navsim `StateIndex`): X, Y, HEADING, VEL_X, VEL_Y, ACC_X, ACC_Y, STEER, STEER_RATE,
ANG_VEL, ANG_ACC — rear axle, global frame, velocities/accelerations in the ego frame.
"""

from __future__ import annotations

import numpy as np

from flowdrive_pipeline.geometry import PACIFICA, local_to_global, normalize_angle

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


def interpolate_poses(
    local_poses: np.ndarray, ego_pose: np.ndarray, interval: float = POSE_INTERVAL
) -> np.ndarray:
    """(B, P, 3) ego-frame poses at interval..P*interval s -> (B, 41, 3) global poses at 10 Hz.

    The initial pose (t = 0) is prepended (transform_trajectory), then nuPlan's
    InterpolatedTrajectory: linear in x, y; heading unwrapped then linear. Times past the last
    pose are clipped to it (get_trajectory_as_array).
    """
    batch, num = local_poses.shape[:2]
    poses = local_to_global(local_poses.astype(np.float64), ego_pose)  # (B, P, 3)
    poses = np.concatenate([np.broadcast_to(ego_pose, (batch, 1, 3)), poses], axis=1)  # (B, P+1, 3)
    poses[..., 2] = np.unwrap(poses[..., 2], axis=1)
    knots = np.arange(num + 1) * interval
    times = np.minimum(np.arange(NUM_STEPS + 1) * DT, knots[-1])  # (41,)
    hi = np.clip(np.searchsorted(knots, times, side="right"), 1, num)
    lo = hi - 1
    w = ((times - knots[lo]) / (knots[hi] - knots[lo]))[None, :, None]  # (1, 41, 1)
    out = poses[:, lo] * (1.0 - w) + poses[:, hi] * w  # (B, 41, 3)
    out[..., 2] = normalize_angle(out[..., 2])
    return out


def _banded_difference(rows: int) -> np.ndarray:
    m = np.zeros((rows, rows + 1))
    m[:, 1:] += np.eye(rows)
    m[:, :-1] -= np.eye(rows)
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
    triangular, so the horizon product A, input B and affine g are propagated as scalars.
    """
    a01 = np.zeros(lateral.shape[0])
    a02 = np.zeros_like(a01)
    a12 = np.zeros_like(a01)
    b0, b1, b2 = np.zeros_like(a01), np.zeros_like(a01), np.zeros_like(a01)
    g0, g1 = np.zeros_like(a01), np.zeros_like(a01)
    for step in range(velocity.shape[1]):
        vdt = velocity[:, step] * DT
        k = vdt / wheel_base
        a02 = a02 + vdt * a12
        a01 = a01 + vdt
        a12 = a12 + k
        b0 = b0 + vdt * b1
        b1 = b1 + k * b2
        b2 = b2 + DT
        g0 = g0 + vdt * g1
        g1 = g1 - vdt * curvature[:, step]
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


def simulate_trajectories(local_poses: np.ndarray, ego_state: np.ndarray) -> np.ndarray:
    """(B, 8, 3) ego-frame predicted poses + (7,) cached ego state -> (B, 41, 11) states."""
    reference = interpolate_poses(local_poses, ego_state[:3])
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
