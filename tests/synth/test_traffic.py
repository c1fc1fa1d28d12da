from __future__ import annotations

import pytest

from flowdrive_pipeline.synth import traffic as tr
from flowdrive_pipeline.synth.town import build_network
from tests.synth.fleets import make_fleet


def test_idm_free_road_and_standstill() -> None:
    p = tr.DriverParams()
    assert tr.idm_acceleration(0.0, 10.0, tr.FAR, 0.0, p) == pytest.approx(p.a_max, rel=1e-4)
    assert tr.idm_acceleration(10.0, 10.0, tr.FAR, 0.0, p) == pytest.approx(0.0, abs=1e-3)
    # at standstill exactly min_gap behind a stopped leader: 1 - 0 - 1 = 0
    assert tr.idm_acceleration(0.0, 10.0, p.min_gap, 0.0, p) == pytest.approx(0.0, abs=1e-9)
    assert tr.idm_acceleration(10.0, 10.0, 10.0, 10.0, p) < -p.b_comf


def test_travel_time() -> None:
    assert tr.travel_time(50.0, 0.0, 1.0, 10.0) == pytest.approx(10.0)  # 50 m accelerating
    assert tr.travel_time(100.0, 0.0, 1.0, 10.0) == pytest.approx(15.0)
    assert tr.travel_time(30.0, 10.0, 1.0, 10.0) == pytest.approx(3.0)




def test_leader_gap_along_lane_and_onto_next_segment() -> None:
    network = build_network("sg-one-north")
    lane = network.lanes[0]
    conn = network.segments[lane.successors[0]]
    fleet = make_fleet([lane.fid, lane.fid, conn.fid], [10.0, 30.0, 5.0], [5.0, 3.0, 2.0])
    fleet.plan = [[conn.fid], [conn.fid], []]
    chains = [tr.path_chain(fleet, i, network) for i in range(3)]
    gap, speed, leader = tr.leader_gaps(fleet, chains, tr.occupancy(fleet, network))
    assert gap[0] == pytest.approx(30.0 - 10.0 - 4.0) and speed[0] == 3.0  # bumper to bumper
    assert gap[1] == pytest.approx(lane.line.length - 30.0 + 5.0 - 4.0) and speed[1] == 2.0
    assert gap[2] == tr.FAR
    assert leader.tolist() == [1, 2, -1]


def test_red_light_stops_a_vehicle_at_the_stop_line() -> None:
    from flowdrive_pipeline.synth.signals import SignalPlan

    network = build_network("sg-one-north")
    lane = network.lanes[0]
    conn = network.segments[lane.successors[0]]
    fleet = make_fleet([lane.fid], [20.0], [8.0])
    fleet.plan = [[conn.fid, conn.successors[0]]]
    chain = tr.path_chain(fleet, 0, network)
    view = tr.next_junction(fleet, 0, chain, network, tr.TRAFFIC_DRIVER)
    assert view is not None and view.connector == conn.fid
    assert view.stop_gap == pytest.approx(lane.stop_s - 20.0 - 2.0)
    plans = [SignalPlan(((9,),), 0.0)] * len(network.junctions)  # arm 9 never exists: all red
    gap = tr.signal_gap(fleet, 0, view, tr.FAR, plans, 0.0, tr.TRAFFIC_DRIVER, network)
    assert gap == pytest.approx(view.stop_gap)
    green = [SignalPlan(((0, 1, 2, 3),), 0.0)] * len(network.junctions)
    fleet.s[0] = lane.stop_s - 10.0  # within the commit distance: commits and goes
    view = tr.next_junction(fleet, 0, tr.path_chain(fleet, 0, network), network, tr.TRAFFIC_DRIVER)
    assert tr.signal_gap(fleet, 0, view, tr.FAR, green, 0.0, tr.TRAFFIC_DRIVER, network) == tr.FAR
    assert fleet.committed[0] == conn.junction
