"""Traffic lane changes: never into a lane blocked ahead."""

from __future__ import annotations

import numpy as np

from flowdrive_pipeline.synth.traffic.fleet import FAR, occupancy
from flowdrive_pipeline.synth.traffic.scenarios.state import ScenarioRates
from tests.synth.traffic.fleets import INNER, NETWORK, OUTER, make_fleet, sim_with


def test_traffic_does_not_change_into_a_lane_blocked_ahead() -> None:
    """A car on the inner lane wants the outer one (whim rate huge); a broken-down car stands on
    the outer lane ahead of it: it stays, where it would change with the outer lane free."""
    from flowdrive_pipeline.synth.traffic.scenarios.lane_changes import traffic_lane_changes

    for blocked in (False, True):
        fleet = make_fleet([INNER.fid, INNER.fid], [10.0, 30.0], [0.0, 10.0])
        if blocked:
            fleet.append(OUTER.fid, 120.0, 0.0, (4.8, 1.95, 1.7), blocker=True)
        sim = sim_with(fleet)
        sim.rates = ScenarioRates(traffic_lane_changes=1e9)
        occupied = occupancy(fleet, NETWORK)
        n = len(fleet)
        traffic_lane_changes(sim, occupied, np.full(n, FAR), np.full(n, -1))
        assert (fleet.seg[1] == OUTER.fid) != blocked, blocked
