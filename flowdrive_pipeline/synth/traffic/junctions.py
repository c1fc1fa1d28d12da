"""Right of way at signalised junctions.

A vehicle may enter a junction when (a) its light stays non-red long enough for it to clear its
connector, (b) no vehicle of another approach is still crossing, (c) there is room after the
junction. It decides once, within its comfortable stopping distance ("commits"), so it neither
runs a red light nor brakes hard at a yellow one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flowdrive_pipeline.synth.map.roads import JUNCTION_HALF, STOP_SETBACK, RoadNetwork
from flowdrive_pipeline.synth.map.signals import ALL_RED_S, SignalPlan
from flowdrive_pipeline.synth.traffic.fleet import FAR, Fleet
from flowdrive_pipeline.synth.traffic.following import (
    TRAFFIC_DRIVER,
    DriverParams,
    curve_speeds,
    travel_time,
)

BOX_SLACK = 2.0  # s of the next phase a vehicle that entered before red may still need
# Left turns accept a gap in oncoming traffic when the oncoming vehicle reaches the junction
# this long after the turner has cleared its connector (follow-up time; HCM's critical gap for a
# left turn from a major road is ~4.1 s, here it is the clearing time + 2 s, longer).
FOLLOW_UP = 2.0
DRIVING_OFF = 3.0  # m/s: a leader this fast beyond the junction will make room
EXPERT_DRIVING_OFF = 5.0


@dataclass
class JunctionView:
    """What a vehicle needs to know about the next junction on its chain."""

    junction: int
    arm: int
    stop_gap: float  # front bumper to stop line (negative once past it)
    clear_distance: float  # reference point travel until the rear clears the connector
    connector_speed: float  # the lowest curve speed on the connector
    connector: int


def next_junction(
    fleet: Fleet, i: int, chain: list[tuple[int, float]], network: RoadNetwork, p: DriverParams
) -> JunctionView | None:
    for fid, start in chain:
        seg = network.segments[fid]
        if not seg.is_connector:
            continue
        if start < -seg.line.length:
            continue
        v_turn = float(np.min(curve_speeds(network, fid, p.a_lat)[1]))
        return JunctionView(
            seg.junction,
            seg.arm,
            start - STOP_SETBACK - fleet.front[i],
            start + seg.line.length + fleet.rear[i] + 0.5,
            v_turn,
            fid,
        )
    return None


def occupied_connectors(fleet: Fleet, network: RoadNetwork, junction: int, skip: int) -> set[int]:
    """Connectors of `junction` that vehicles are on or committed to (vehicle `skip` aside)."""
    out = set()
    for j in np.flatnonzero(fleet.committed == junction):
        if j != skip:
            out.add(int(fleet.commit_conn[j]))
    for j, f in enumerate(fleet.seg.tolist()):
        seg = network.segments[f]
        if j != skip and seg.is_connector and seg.junction == junction:
            out.add(f)
    return out


def oncoming_traffic(
    fleet: Fleet,
    network: RoadNetwork,
    i: int,
    view: JunctionView,
    plans: list[SignalPlan],
    t: float,
    p: DriverParams,
) -> bool:
    """A yielding (left) turn: an oncoming vehicle heading for a crossing connector on green
    that reaches vehicle i's path before i has cleared its connector + FOLLOW_UP s. Oncoming
    left turners are ignored: they yield in turn."""
    crossing = network.conflicts[view.connector]
    clear = travel_time(max(view.clear_distance, 0.0), float(fleet.v[i]), p.a_max,
                        view.connector_speed)
    for j, f in enumerate(fleet.seg.tolist()):
        seg = network.segments[f]
        if j == i or seg.is_connector or seg.junction != view.junction or not fleet.plan[j]:
            continue
        nxt = fleet.plan[j][0]
        if nxt not in crossing or network.segments[nxt].turn == "left":
            continue
        if plans[view.junction].is_red(seg.arm, t) or fleet.parked[j] or fleet.blocker[j]:
            continue
        # to where its lanes cross the turner's path, about half-way into the box
        to_path = seg.line.length - float(fleet.s[j]) - float(fleet.front[j]) + JUNCTION_HALF / 2
        # at its speed; a slow or standing one (a queue moving off) speeding up to 8 m/s
        v_j = float(fleet.v[j])
        arrival = travel_time(max(to_path, 0.0), v_j, TRAFFIC_DRIVER.a_max, max(v_j, 8.0))
        if arrival < clear + FOLLOW_UP:
            return True
    return False


def may_enter(
    fleet: Fleet,
    i: int,
    view: JunctionView,
    gap_after: float,
    plans: list[SignalPlan],
    t: float,
    p: DriverParams,
    network: RoadNetwork,
    lead_speed: float = 0.0,
    light: bool = True,
) -> bool:
    """Light long enough non-red (see `DriverParams.clear_before_red`; unchecked when not
    `light`), no crossing vehicle in the junction (nor an oncoming one in time, for a left
    turn), and room after the junction."""
    v = float(fleet.v[i])
    to_red = plans[view.junction].time_to_red(view.arm, t)
    time_clear = travel_time(max(view.clear_distance, 0.0), v, p.a_max, view.connector_speed)
    if not light:
        light_ok = True
    elif p.clear_before_red:
        light_ok = to_red >= time_clear + p.clear_margin
    else:
        into_box = max(view.stop_gap, 0.0) + STOP_SETBACK
        time_enter = travel_time(into_box, v, p.a_max, view.connector_speed)
        light_ok = to_red >= time_enter + p.clear_margin and (
            to_red + ALL_RED_S + BOX_SLACK >= time_clear
        )
    if not light_ok:
        return False
    if occupied_connectors(fleet, network, view.junction, i) & network.conflicts[view.connector]:
        return False
    if network.segments[view.connector].turn == "left" and oncoming_traffic(
        fleet, network, i, view, plans, t, p
    ):
        return False
    if gap_after > view.clear_distance - fleet.front[i] + fleet.length[i] + 2.0:
        return True  # room for it after the junction
    # or a leader driving off makes room, as drivers assume; the expert, never to be caught in
    # the box when its light turns red, only behind a brisk one
    return lead_speed >= (EXPERT_DRIVING_OFF if p.clear_before_red else DRIVING_OFF)


def signal_gap(
    fleet: Fleet,
    i: int,
    view: JunctionView | None,
    gap_after: float,
    plans: list[SignalPlan],
    t: float,
    p: DriverParams,
    network: RoadNetwork,
    lead_speed: float = 0.0,
) -> float:
    """Gap to the stop line when vehicle i must stop there, else FAR; updates commitment.
    `gap_after`: reference point to the leader's rear; `lead_speed`: the leader's speed."""
    if view is None or view.stop_gap < -0.5 or fleet.committed[i] == view.junction:
        return FAR
    go = may_enter(fleet, i, view, gap_after, plans, t, p, network, lead_speed)
    v = float(fleet.v[i])
    commit_distance = v * v / (2.0 * 1.5) + 2.0
    if go and view.stop_gap <= commit_distance:
        fleet.committed[i] = view.junction
        fleet.commit_arm[i] = view.arm
        fleet.commit_conn[i] = view.connector
        return FAR
    if not go and p.clear_before_red and keeps_going_on_green(
        fleet, i, view, gap_after, plans, t, p, network, lead_speed, commit_distance
    ):
        return FAR
    return view.stop_gap if not go else FAR


def keeps_going_on_green(
    fleet: Fleet,
    i: int,
    view: JunctionView,
    gap_after: float,
    plans: list[SignalPlan],
    t: float,
    p: DriverParams,
    network: RoadNetwork,
    lead_speed: float,
    commit_distance: float,
) -> bool:
    """A driver sees the lamp, not the time left: on green, with nothing else in the way, the
    expert drives on until it must decide (its commit distance + 0.5 s), and stops for a light
    about to change only from there, firmly, as drivers do at a yellow."""
    if view.stop_gap <= commit_distance + 0.5 * float(fleet.v[i]):
        return False
    if plans[view.junction].state(view.arm, t) != "green":
        return False
    return may_enter(fleet, i, view, gap_after, plans, t, p, network, lead_speed, light=False)


def release_commitments(fleet: Fleet, network: RoadNetwork) -> None:
    """A vehicle stops blocking its junction once its rear is off the connector."""
    for i in np.flatnonzero(fleet.committed >= 0):
        seg = network.segments[int(fleet.seg[i])]
        if (
            not seg.is_connector
            and seg.junction != fleet.committed[i]
            and fleet.s[i] - fleet.rear[i] > 0.5
        ):
            fleet.committed[i] = -1
            fleet.commit_arm[i] = -1
            fleet.commit_conn[i] = -1
