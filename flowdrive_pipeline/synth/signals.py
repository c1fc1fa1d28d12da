"""Traffic-light cycles: opposite approaches share a phase, then an all-vehicle-red walk phase.

Per phase: green, yellow, then an all-red gap before the next phase's green, so a vehicle
that entered on green or yellow clears the box before crossing traffic moves. Left turns in a
shared phase yield to oncoming traffic (traffic.py `may_enter`). Pedestrians cross
every arm of the junction during the walk phase ("Barnes dance"), when all vehicles are stopped.
A light is red for a connector whenever its approach is not green or yellow (navsim reads only
RED / GREEN: yellow is logged as not red).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GREEN_S = 16.0
YELLOW_S = 3.0
ALL_RED_S = 1.5
WALK_S = 12.0
APPROACH_S = GREEN_S + YELLOW_S + ALL_RED_S


@dataclass(frozen=True)
class SignalPlan:
    """The fixed-time plan of one junction; `offset` shifts the cycle (random per log)."""

    phases: tuple[tuple[int, ...], ...]  # approach arms green together, in phase order
    offset: float

    @property
    def cycle(self) -> float:
        return len(self.phases) * APPROACH_S + WALK_S

    def _phase_time(self, t: float) -> tuple[int, float]:
        """(phase index, seconds into it); index len(arms) is the walk phase."""
        tc = (t + self.offset) % self.cycle
        k = min(int(tc // APPROACH_S), len(self.phases))
        return k, tc - k * APPROACH_S

    def is_red(self, arm: int, t: float) -> bool:
        k, into = self._phase_time(t)
        return not (k < len(self.phases) and arm in self.phases[k] and into < GREEN_S + YELLOW_S)

    def time_to_red(self, arm: int, t: float) -> float:
        """Seconds until the approach turns red (0 when it is red now)."""
        k, into = self._phase_time(t)
        if k < len(self.phases) and arm in self.phases[k] and into < GREEN_S + YELLOW_S:
            return GREEN_S + YELLOW_S - into
        return 0.0

    def walk_remaining(self, t: float) -> float:
        """Seconds left in the walk phase (0 outside it)."""
        k, into = self._phase_time(t)
        return WALK_S - into if k == len(self.phases) else 0.0


def signal_plans(arms_per_junction: list[list[int]], rng: np.random.Generator) -> list[SignalPlan]:
    """One plan per junction: east-west and north-south phases, random order and offset."""
    plans = []
    for arms in arms_per_junction:
        phases = [
            p
            for p in (tuple(a for a in arms if a % 2 == 0), tuple(a for a in arms if a % 2 == 1))
            if p
        ]
        if rng.random() < 0.5:
            phases.reverse()
        plan = SignalPlan(tuple(phases), 0.0)
        plans.append(SignalPlan(plan.phases, float(rng.uniform(0.0, plan.cycle))))
    return plans
