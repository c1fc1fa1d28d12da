"""Blocked lanes: a blockage never closes the road beside another."""

from __future__ import annotations

import pytest

from tests.synth.traffic.fleets import INNER, OUTER, make_fleet, sim_with


@pytest.mark.parametrize("hold, closes", [(0.0, False), (25.0, True)])
def test_a_blockage_never_closes_the_road_beside_another(hold: float, closes: bool) -> None:
    """Cones stand in the inner lane 200 m on: no lane of that road takes a second blockage,
    not even far from the first; a double-parked car blocks only until it leaves."""
    from flowdrive_pipeline.synth.traffic.scenarios.obstacles import _road_stays_open

    fleet = make_fleet([INNER.fid], [20.0], [10.0])
    assert _road_stays_open(sim_with(fleet), OUTER.fid)
    fleet.append(INNER.fid, 200.0, 0.0, (4.8, 1.95, 1.7), hold_until=10.0 + hold)
    sim = sim_with(fleet)
    assert _road_stays_open(sim, OUTER.fid) != closes
    assert _road_stays_open(sim, INNER.fid)  # its own lane: lane_free's spacing decides there
    fleet.blocker[1] = True
    assert not _road_stays_open(sim, OUTER.fid)
