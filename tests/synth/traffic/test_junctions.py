"""Right of way at junctions: red lights, yielding left turns, entering and clearing the box."""

from __future__ import annotations

import pytest

from flowdrive_pipeline.synth.map.town import build_network
from flowdrive_pipeline.synth.traffic.fleet import FAR, path_chain
from flowdrive_pipeline.synth.traffic.following import TRAFFIC_DRIVER
from flowdrive_pipeline.synth.traffic.junctions import (
    may_enter,
    next_junction,
    oncoming_traffic,
    signal_gap,
)
from tests.synth.traffic.fleets import make_fleet


def test_red_light_stops_a_vehicle_at_the_stop_line() -> None:
    from flowdrive_pipeline.synth.map.signals import SignalPlan

    network = build_network("sg-one-north")
    lane = network.lanes[0]
    conn = network.segments[lane.successors[0]]
    fleet = make_fleet([lane.fid], [20.0], [8.0])
    fleet.plan = [[conn.fid, conn.successors[0]]]
    chain = path_chain(fleet, 0, network)
    view = next_junction(fleet, 0, chain, network, TRAFFIC_DRIVER)
    assert view is not None and view.connector == conn.fid
    assert view.stop_gap == pytest.approx(lane.stop_s - 20.0 - 2.0)
    plans = [SignalPlan(((9,),), 0.0)] * len(network.junctions)  # arm 9 never exists: all red
    gap = signal_gap(fleet, 0, view, FAR, plans, 0.0, TRAFFIC_DRIVER, network)
    assert gap == pytest.approx(view.stop_gap)
    green = [SignalPlan(((0, 1, 2, 3),), 0.0)] * len(network.junctions)
    fleet.s[0] = lane.stop_s - 10.0  # within the commit distance: commits and goes
    view = next_junction(fleet, 0, path_chain(fleet, 0, network), network, TRAFFIC_DRIVER)
    assert signal_gap(fleet, 0, view, FAR, green, 0.0, TRAFFIC_DRIVER, network) == FAR
    assert fleet.committed[0] == conn.junction


def _left_turn_setup() -> tuple[object, object, object, object]:
    """A 4-way junction: an inner lane with a left connector, and a straight-going lane of the
    opposite approach whose connector crosses that left turn."""
    network = build_network("us-nv-las-vegas-strip")
    for conn in network.connectors:
        if conn.turn != "left":
            continue
        opposite = network.junctions[conn.junction].incoming.get((conn.arm + 2) % 4, [])
        for fid in opposite:
            lane = network.segments[fid]
            straight = [c for c in lane.successors if network.segments[c].turn == "straight"]
            if straight and straight[0] in network.conflicts[conn.fid]:
                return network, network.segments[conn.predecessors[0]], conn, (lane, straight[0])
    raise AssertionError("no unprotected left turn in the town")


def _green_for(seconds: float, arm: int, junctions: int) -> list:
    """Plans where `arm` turns red `seconds` (<= green + yellow) from t = 0 (one phase)."""
    from flowdrive_pipeline.synth.map.signals import GREEN_S, YELLOW_S, SignalPlan

    return [SignalPlan(((arm,),), GREEN_S + YELLOW_S - seconds)] * junctions


@pytest.mark.parametrize(
    ("distance", "speed", "yields"), [(30.0, 10.0, True), (140.0, 8.0, False), (68.0, 0.0, False)]
)
def test_left_turn_yields_only_to_oncoming_traffic_that_arrives_in_time(
    distance: float, speed: float, yields: bool
) -> None:
    """Gap acceptance: the turner (at its stop line, moving slowly) waits for an oncoming car
    30 m out at 10 m/s, and turns in front of one 140 m out at 8 m/s (~18 s away) or one
    standing 68 m out (~13 s away when it moves off)."""
    network, lane, conn, (opp, opp_conn) = _left_turn_setup()
    fleet = make_fleet(
        [lane.fid, opp.fid], [lane.stop_s - 4.0, opp.line.length - distance], [2.0, speed]
    )
    fleet.plan = [
        [conn.fid, conn.successors[0]],
        [opp_conn, network.segments[opp_conn].successors[0]],
    ]
    view = next_junction(fleet, 0, path_chain(fleet, 0, network), network, TRAFFIC_DRIVER)
    plans = _green_for(18.0, conn.arm, len(network.junctions))
    plans = [type(p)(((conn.arm, (conn.arm + 2) % 4),), p.offset) for p in plans]
    assert oncoming_traffic(fleet, network, 0, view, plans, 0.0, TRAFFIC_DRIVER) == yields
    go = may_enter(fleet, 0, view, FAR, plans, 0.0, TRAFFIC_DRIVER, network)
    assert go == (not yields)


def _standing_at_a_stop_line() -> tuple:
    """(network, lane, fleet, view): one car standing 4 m before a stop line, planned across."""
    network = build_network("sg-one-north")
    lane = network.lanes[0]
    conn = network.segments[lane.successors[0]]
    fleet = make_fleet([lane.fid], [lane.stop_s - 4.0], [0.0])
    fleet.plan = [[conn.fid, conn.successors[0]]]
    view = next_junction(fleet, 0, path_chain(fleet, 0, network), network, TRAFFIC_DRIVER)
    return network, lane, fleet, view


def test_traffic_enters_late_in_the_green_the_expert_clears_before_red() -> None:
    """Standing at the stop line with 7 s to red: traffic enters (clearing in the all-red), the
    expert, who must be off the connector before red (navsim TLC), waits."""
    from flowdrive_pipeline.synth.traffic.expert import EGO_DRIVER

    network, lane, fleet, view = _standing_at_a_stop_line()
    plans = _green_for(7.0, lane.arm, len(network.junctions))
    assert may_enter(fleet, 0, view, FAR, plans, 0.0, TRAFFIC_DRIVER, network)
    assert not may_enter(fleet, 0, view, FAR, plans, 0.0, EGO_DRIVER, network)
    late = _green_for(2.0, lane.arm, len(network.junctions))  # too late to enter for anyone
    assert not may_enter(fleet, 0, view, FAR, late, 0.0, TRAFFIC_DRIVER, network)


def test_traffic_follows_a_leader_driving_off_the_expert_waits_for_room() -> None:
    """No room after the junction yet: traffic enters behind a leader driving off at >= 3 m/s,
    the expert only behind one driving off briskly (>= 5 m/s)."""
    from flowdrive_pipeline.synth.traffic.expert import EGO_DRIVER

    network, lane, fleet, view = _standing_at_a_stop_line()
    plans = _green_for(18.0, lane.arm, len(network.junctions))
    short = view.clear_distance  # the leader's rear just past the connector: no room behind it
    for lead_speed, traffic_goes, expert_goes in (
        (0.0, False, False),
        (4.0, True, False),
        (6.0, True, True),
    ):
        args = (fleet, 0, view, short, plans, 0.0)
        assert may_enter(*args, TRAFFIC_DRIVER, network, lead_speed) == traffic_goes
        assert may_enter(*args, EGO_DRIVER, network, lead_speed) == expert_goes
    roomy = view.clear_distance + fleet.length[0] + 3.0
    assert may_enter(fleet, 0, view, roomy, plans, 0.0, EGO_DRIVER, network, 0.0)


@pytest.mark.parametrize(
    ("stop_gap", "to_red", "brakes"),
    [(80.0, 5.0, False), (30.0, 5.0, True), (80.0, 2.0, True), (80.0, 0.0, True)],
)
def test_the_expert_drives_on_at_green_until_it_must_decide(
    stop_gap: float, to_red: float, brakes: bool
) -> None:
    """At 10 m/s, 5 s before red (still green) it cannot clear the junction: 80 m out it drives
    on (a driver sees green, not the time left), within its commit distance (35 m + 0.5 s) it
    stops; on yellow or red it stops from anywhere."""
    from flowdrive_pipeline.synth.traffic.expert import EGO_DRIVER

    network = build_network("sg-one-north")
    lane = next(lane for lane in network.lanes if lane.stop_s > 100.0)
    conn = network.segments[lane.successors[0]]
    fleet = make_fleet([lane.fid], [lane.stop_s - stop_gap - 2.0], [10.0])
    fleet.plan = [[conn.fid, conn.successors[0]]]
    view = next_junction(fleet, 0, path_chain(fleet, 0, network), network, EGO_DRIVER)
    plans = _green_for(to_red, lane.arm, len(network.junctions))
    if to_red == 0.0:
        plans = [type(p)(((9,),), 0.0) for p in plans]  # no arm ever green
    gap = signal_gap(fleet, 0, view, FAR, plans, 0.0, EGO_DRIVER, network)
    assert (gap == pytest.approx(view.stop_gap)) if brakes else (gap == FAR)
