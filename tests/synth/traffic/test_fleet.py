"""The fleet: lateral manoeuvres (the pose kept, the old lane held), the turns traffic chooses."""

from __future__ import annotations

import numpy as np
import pytest

from flowdrive_pipeline.synth.map.roads import LANE_WIDTH
from flowdrive_pipeline.synth.map.town import build_network
from flowdrive_pipeline.synth.traffic.fleet import (
    DT,
    TURN_WEIGHTS,
    SegmentTable,
    choose_successor,
    lateral_offsets,
    occupancy,
    start_lane_change,
    update_lateral,
)
from flowdrive_pipeline.synth.traffic.world import fleet_poses
from tests.synth.traffic.fleets import INNER, NETWORK, OUTER, make_fleet


def test_traffic_mostly_goes_straight() -> None:
    network = build_network("us-nv-las-vegas-strip")
    lane = next(
        l
        for l in network.lanes
        if {network.segments[c].turn for c in l.successors} == {"straight", "left"}
    )
    rng = np.random.default_rng(0)
    picks = [
        network.segments[choose_successor(network, lane.fid, rng)].turn for _ in range(2000)
    ]
    share = picks.count("straight") / len(picks)
    weights = TURN_WEIGHTS
    assert share == pytest.approx(
        weights["straight"] / (weights["straight"] + weights["left"]), abs=0.04
    )


def test_lane_change_keeps_the_pose_and_ends_on_the_new_lane() -> None:
    fleet = make_fleet([INNER.fid], [40.0], [10.0])
    table = SegmentTable(NETWORK)
    before = fleet_poses(fleet, table)[0]
    start_lane_change(fleet, 0, OUTER.fid, NETWORK, 30.0)
    after = fleet_poses(fleet, table)[0]
    assert fleet.seg[0] == OUTER.fid and fleet.lat0[0] == pytest.approx(LANE_WIDTH)
    assert np.allclose(before[:2], after[:2], atol=0.05)  # no jump sideways
    for _ in range(40):  # 40 m at 10 m/s > 30 m
        fleet.s = fleet.s + fleet.v * DT
        update_lateral(fleet)
    assert fleet.lat0[0] == 0.0 and fleet.old_lane[0] == -1
    d, slope = lateral_offsets(fleet)
    assert d[0] == 0.0 and slope[0] == 0.0


def test_a_lane_changer_holds_its_old_lane_until_most_of_the_move() -> None:
    fleet = make_fleet([INNER.fid, INNER.fid], [40.0, 10.0], [10.0, 10.0])
    start_lane_change(fleet, 0, OUTER.fid, NETWORK, 30.0)
    occupied = occupancy(fleet, NETWORK)
    assert 0 in [j for j, _ in occupied[INNER.fid]] and 0 in [j for j, _ in occupied[OUTER.fid]]
    fleet.lat_travel[0] = 0.8 * 30.0  # past OLD_LANE_RELEASE of the move
    occupied = occupancy(fleet, NETWORK)
    assert 0 not in [j for j, _ in occupied[INNER.fid]]
    # a car parked in the strip is on no lane
    fleet.parked[1] = True
    assert 1 not in [j for j, _ in occupancy(fleet, NETWORK).get(INNER.fid, [])]
