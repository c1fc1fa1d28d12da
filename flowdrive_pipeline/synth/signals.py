"""Traffic-light cycles: one protected phase per approach, then an all-vehicle-red walk phase.

Per approach: green, yellow, then an all-red gap before the next approach's green, so a vehicle
that entered on green or yellow clears the box before crossing traffic moves. Pedestrians cross
every arm of the junction during the walk phase ("Barnes dance"), when all vehicles are stopped.
A light is red for a connector whenever its approach is not green or yellow (navsim reads only
RED / GREEN: yellow is logged as not red).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GREEN_S = 8.0
YELLOW_S = 3.0
ALL_RED_S = 1.5
WALK_S = 12.0
APPROACH_S = GREEN_S + YELLOW_S + ALL_RED_S


@dataclass(frozen=True)
class SignalPlan:
    """The fixed-time plan of one junction; `offset` shifts the cycle (random per log)."""

    arms: tuple[int, ...]  # approach arms in phase order
    offset: float

    @property
    def cycle(self) -> float:
        return len(self.arms) * APPROACH_S + WALK_S

    def _phase_time(self, t: float) -> tuple[int, float]:
        """(phase index, seconds into it); index len(arms) is the walk phase."""
        tc = (t + self.offset) % self.cycle
        k = min(int(tc // APPROACH_S), len(self.arms))
        return k, tc - k * APPROACH_S

    def is_red(self, arm: int, t: float) -> bool:
        k, into = self._phase_time(t)
        return not (k < len(self.arms) and self.arms[k] == arm and into < GREEN_S + YELLOW_S)

    def time_to_red(self, arm: int, t: float) -> float:
        """Seconds until the approach turns red (0 when it is red now)."""
        k, into = self._phase_time(t)
        if k < len(self.arms) and self.arms[k] == arm and into < GREEN_S + YELLOW_S:
            return GREEN_S + YELLOW_S - into
        return 0.0

    def walk_remaining(self, t: float) -> float:
        """Seconds left in the walk phase (0 outside it)."""
        k, into = self._phase_time(t)
        return WALK_S - into if k == len(self.arms) else 0.0


def signal_plans(arms_per_junction: list[list[int]], rng: np.random.Generator) -> list[SignalPlan]:
    """One plan per junction with a random offset and a random phase order."""
    plans = []
    for arms in arms_per_junction:
        order = tuple(int(a) for a in rng.permutation(arms))
        plan = SignalPlan(order, 0.0)
        plans.append(SignalPlan(order, float(rng.uniform(0.0, plan.cycle))))
    return plans
