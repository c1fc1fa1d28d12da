"""Where a log starts: the ego meets its first light on green, or on a red start turning red."""

from __future__ import annotations

import numpy as np
import pytest

from tests.synth.traffic.fleets import NETWORK


@pytest.mark.parametrize("red", [False, True])
def test_ego_starts_to_meet_its_first_light_green_or_red(red: bool) -> None:
    """The ego starts so it reaches its first stop line (at ~9 m/s after the warm-up) on green,
    or 6-11 s after the light turned red (still red 8 s later); on a red start its lane ahead is
    empty."""
    from flowdrive_pipeline.synth.map.signals import signal_plans
    from flowdrive_pipeline.synth.traffic.spawn import WorldParams, red_before_arrival, spawn_fleet

    params = WorldParams()
    reds = 0
    for seed in range(6):
        rng = np.random.default_rng(seed)
        plans = signal_plans([j.arms for j in NETWORK.junctions], rng)
        fleet = spawn_fleet(NETWORK, params, rng, plans, red_start=red)
        lane = NETWORK.segments[int(fleet.seg[0])]
        arrival = params.warmup_s + (lane.stop_s - fleet.s[0]) / 9.0
        plan = plans[lane.junction]
        if red:
            ahead = (fleet.seg[1:] == lane.fid) & (fleet.s[1:] > fleet.s[0])
            assert not ahead.any()
        if red and red_before_arrival(plan, lane.arm, arrival):
            assert plan.is_red(lane.arm, arrival)
            reds += 1
        else:  # green starts, and red ones where the town's plans have no such light
            assert plan.time_to_red(lane.arm, arrival) >= 6.0
    assert reds >= (4 if red else 0)
