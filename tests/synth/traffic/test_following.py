"""Car following: IDM, travel times and the leader of each vehicle along its chain."""

from __future__ import annotations

import pytest

from flowdrive_pipeline.synth.map.town import build_network
from flowdrive_pipeline.synth.traffic.fleet import FAR, occupancy, path_chain
from flowdrive_pipeline.synth.traffic.following import (
    DriverParams,
    idm_acceleration,
    leader_gaps,
    travel_time,
)
from tests.synth.traffic.fleets import make_fleet


def test_idm_free_road_and_standstill() -> None:
    p = DriverParams()
    assert idm_acceleration(0.0, 10.0, FAR, 0.0, p) == pytest.approx(p.a_max, rel=1e-4)
    assert idm_acceleration(10.0, 10.0, FAR, 0.0, p) == pytest.approx(0.0, abs=1e-3)
    # at standstill exactly min_gap behind a stopped leader: 1 - 0 - 1 = 0
    assert idm_acceleration(0.0, 10.0, p.min_gap, 0.0, p) == pytest.approx(0.0, abs=1e-9)
    assert idm_acceleration(10.0, 10.0, 10.0, 10.0, p) < -p.b_comf


def test_travel_time() -> None:
    assert travel_time(50.0, 0.0, 1.0, 10.0) == pytest.approx(10.0)  # 50 m accelerating
    assert travel_time(100.0, 0.0, 1.0, 10.0) == pytest.approx(15.0)
    assert travel_time(30.0, 10.0, 1.0, 10.0) == pytest.approx(3.0)


def test_leader_gap_along_lane_and_onto_next_segment() -> None:
    network = build_network("sg-one-north")
    lane = network.lanes[0]
    conn = network.segments[lane.successors[0]]
    fleet = make_fleet([lane.fid, lane.fid, conn.fid], [10.0, 30.0, 5.0], [5.0, 3.0, 2.0])
    fleet.plan = [[conn.fid], [conn.fid], []]
    chains = [path_chain(fleet, i, network) for i in range(3)]
    gap, speed, leader = leader_gaps(fleet, chains, occupancy(fleet, network))
    assert gap[0] == pytest.approx(30.0 - 10.0 - 4.0) and speed[0] == 3.0  # bumper to bumper
    assert gap[1] == pytest.approx(lane.line.length - 30.0 + 5.0 - 4.0) and speed[1] == 2.0
    assert gap[2] == FAR
    assert leader.tolist() == [1, 2, -1]
