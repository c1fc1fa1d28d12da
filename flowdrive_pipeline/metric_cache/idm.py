"""navsim's Intelligent Driver Model step, exactly as PDM-Closed unrolls it.

navsim `pdm_planner/proposal/batch_idm_policy.py::BatchIDMPolicy.propagate`: one explicit Euler
step of IDM for a batch of followers, each with its own leader and parameters. Its quirks are
kept because the EP normaliser depends on them:
- the acceleration exponent is fixed at 10 in the code ("TODO: add as parameter"), not the
  textbook 4;
- the gap is `lead progress - own progress - lead rear length`, clamped from below at the
  minimum gap (navsim: "clamp to avoid zero division");
- explicit Euler: progress advances with the old velocity; velocity is not clamped at 0.

    params = IDMParameters()                      # metric_cache_processor.py constants
    progress, velocity = idm_step(progress, velocity, lead, targets, params, dt=0.1)

Shared with the reactive-traffic scorer; arrays broadcast, shapes (B,) throughout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ACCELERATION_EXPONENT = 10  # batch_idm_policy.py: acceleration_exponent = 10 (hard-coded)
SPEED_LIMIT_FRACTIONS = (0.2, 0.4, 0.6, 0.8, 1.0)  # metric_cache_processor.py
FALLBACK_TARGET_VELOCITY = 15.0  # m/s, metric_cache_processor.py


@dataclass(frozen=True)
class IDMParameters:
    """BatchIDMPolicy parameters as navsim's metric caching sets them."""

    min_gap: float = 1.0  # min_gap_to_lead_agent [m]
    headway_time: float = 1.5  # [s]
    accel_max: float = 1.5  # [m/s^2]
    decel_max: float = 3.0  # positive [m/s^2]


@dataclass
class LeadingAgent:
    """The object each follower reacts to (navsim `LeadingAgentIndex`), all (B,)."""

    progress: np.ndarray  # along the follower's path [m]
    velocity: np.ndarray  # projected on the follower's heading [m/s]
    length_rear: np.ndarray  # subtracted from the gap [m]


def target_velocities(speed_limit: float | None) -> np.ndarray:
    """(5,) IDM target speeds: fractions of the lane's speed limit, or of 15 m/s without one
    (BatchIDMPolicy.update)."""
    base = FALLBACK_TARGET_VELOCITY if speed_limit is None else speed_limit
    return np.asarray(SPEED_LIMIT_FRACTIONS, np.float64) * base


def idm_step(
    progress: np.ndarray,
    velocity: np.ndarray,
    lead: LeadingAgent,
    target_velocity: np.ndarray,
    params: IDMParameters,
    dt: float,
) -> tuple[np.ndarray, np.ndarray]:
    """One BatchIDMPolicy.propagate step: (B,) progress and velocity -> the next ones.

    The operations follow navsim's order so the result is the same to the last bit.
    """
    # desired gap s* (batch_idm_policy.py: s_star)
    s_star = (
        params.min_gap
        + velocity * params.headway_time
        + (velocity * (velocity - lead.velocity))
        / (2 * np.sqrt(params.accel_max * params.decel_max))
    )
    # actual gap, clamped at the minimum gap (s_alpha)
    s_alpha = np.maximum(lead.progress - progress - lead.length_rear, params.min_gap)
    accel = params.accel_max * (
        1 - (velocity / target_velocity) ** ACCELERATION_EXPONENT - (s_star / s_alpha) ** 2
    )
    accel = np.clip(accel, -params.decel_max, params.accel_max)
    return progress + dt * velocity, velocity + dt * accel
