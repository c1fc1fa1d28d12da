"""Car following: IDM, travel times, the leader along each chain, gaps on a neighbouring lane."""

from __future__ import annotations

import pytest

from flowdrive_pipeline.synth.map.town import build_network
from flowdrive_pipeline.synth.traffic.fleet import FAR, occupancy, path_chain, station_on
from flowdrive_pipeline.synth.traffic.following import (
    DriverParams,
    idm_acceleration,
    lane_change_gaps,
    lane_change_safe,
    leader_gaps,
    travel_time,
)
from tests.synth.traffic.fleets import INNER, NETWORK, OUTER, make_fleet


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


def test_lane_change_gaps_and_safety() -> None:
    fleet = make_fleet([INNER.fid, OUTER.fid, OUTER.fid], [50.0, 40.0, 90.0], [10.0, 12.0, 10.0])
    occupied = occupancy(fleet, NETWORK)
    ahead, behind, v_b, j_b = lane_change_gaps(fleet, 0, OUTER.fid, NETWORK, occupied)
    s_t = station_on(NETWORK, 50.0, INNER.fid, OUTER.fid)
    assert j_b == 1 and v_b == 12.0
    assert behind == pytest.approx(s_t - 2.0 - (40.0 + 2.0))
    assert ahead == pytest.approx(90.0 - 2.0 - (s_t + 2.0))
    assert not lane_change_safe(fleet, 0, OUTER.fid, NETWORK, occupied)  # 6 m behind: no
    fleet.s[1] = 5.0
    assert lane_change_safe(fleet, 0, OUTER.fid, NETWORK, occupancy(fleet, NETWORK))


def test_leader_index_and_the_vehicle_appended() -> None:
    fleet = make_fleet([INNER.fid], [10.0], [5.0])
    j = fleet.append(INNER.fid, 40.0, 0.0, (10.0, 2.6, 1.0), kind=1, blocker=True)
    assert (
        j == 1
        and len(fleet) == 2
        and len(fleet.plan) == 2
        and fleet.blocker.tolist()
        == [
            False,
            True,
        ]
    )
    chains = [path_chain(fleet, i, NETWORK) for i in range(2)]
    gap, _, leader = leader_gaps(fleet, chains, occupancy(fleet, NETWORK))
    assert leader[0] == 1 and gap[0] == pytest.approx(40.0 - 5.0 - 10.0 - 2.0)
