from __future__ import annotations

import numpy as np
import pytest

from flowdrive_pipeline.synth.signals import (
    APPROACH_S,
    GREEN_S,
    WALK_S,
    YELLOW_S,
    SignalPlan,
    signal_plans,
)


def test_phases_in_order_with_all_red_and_walk() -> None:
    plan = SignalPlan(((0, 2), (1, 3)), offset=0.0)
    assert plan.cycle == pytest.approx(2 * APPROACH_S + WALK_S)
    assert not plan.is_red(0, 0.0) and not plan.is_red(2, 0.0) and plan.is_red(1, 0.0)
    assert plan.time_to_red(0, 1.0) == pytest.approx(GREEN_S + YELLOW_S - 1.0)
    assert not plan.is_red(0, GREEN_S + 0.5)  # yellow is logged as not red
    assert plan.is_red(0, GREEN_S + YELLOW_S + 0.1)  # all-red gap: everyone red
    assert plan.is_red(1, GREEN_S + YELLOW_S + 0.1)
    assert not plan.is_red(1, APPROACH_S + 0.1)
    walk_start = 2 * APPROACH_S
    assert plan.walk_remaining(walk_start + 2.0) == pytest.approx(WALK_S - 2.0)
    assert all(plan.is_red(a, walk_start + 2.0) for a in range(4))
    assert plan.walk_remaining(1.0) == 0.0


def test_offset_shifts_the_cycle() -> None:
    plan = SignalPlan(((0,), (1,)), offset=APPROACH_S)
    assert plan.is_red(0, 0.0) and not plan.is_red(1, 0.0)


def test_plans_pair_opposite_arms() -> None:
    plans = signal_plans([[0, 1, 2, 3], [0, 1, 2]], np.random.default_rng(0))
    assert sorted(map(sorted, plans[0].phases)) == [[0, 2], [1, 3]]
    assert sorted(map(sorted, plans[1].phases)) == [[0, 2], [1]]
