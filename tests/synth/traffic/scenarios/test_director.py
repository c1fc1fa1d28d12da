"""The director: a slow car that can no longer serve its scenario is let go."""

from __future__ import annotations

import pytest

from flowdrive_pipeline.synth.traffic.fleet import SegmentTable
from flowdrive_pipeline.synth.traffic.world import fleet_poses
from tests.synth.traffic.fleets import INNER, NETWORK, OUTER, make_fleet, sim_with


@pytest.mark.parametrize("kind, lane, s, in_play", [
    ("cut_in", "outer", 60.0, True),  # beside and ahead of the ego
    ("cut_in", "inner", 60.0, False),  # in the ego's lane: a leader, no cut-in
    ("cut_in", "outer", 25.0, False),  # the ego has passed it
    ("lead_brake", "inner", 160.0, False),  # drove off 120 m ahead
    ("lead_brake", "inner", 120.0, True),
])  # fmt: skip
def test_a_slow_car_that_can_no_longer_serve_its_scenario_is_let_go(
    kind: str, lane: str, s: float, in_play: bool
) -> None:
    from flowdrive_pipeline.synth.traffic.scenarios.director import _helper_in_play

    fid = INNER.fid if lane == "inner" else OUTER.fid
    fleet = make_fleet([INNER.fid, fid], [40.0, s], [10.0, 4.0])
    sim = sim_with(fleet)
    sim.helper[kind] = 1
    poses = fleet_poses(fleet, SegmentTable(NETWORK))
    assert _helper_in_play(sim, poses, kind) == in_play
