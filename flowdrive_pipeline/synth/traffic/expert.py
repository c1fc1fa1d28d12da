"""The expert ego: route choice at junctions, lane changes, comfortable speed control.

The ego is vehicle 0 of the fleet with its reference point at the rear axle (NAVSIM's ego
frame). It picks a connector on entering each lane (straight 0.8, right 1, a left turn
`left_weight`, from any lane of the roadblock: a driver with somewhere to go turns at most
junctions, and a turn is what an ego-status planner cannot time); a turn from the wrong lane,
or a blockage in its lane, asks for a lane change to the neighbouring lane, done only with
safe gaps as a quintic lateral profile (behind a blockage from low speed over a short
distance, after hanging back to make room).
Acceleration is the IDM response to moving vehicles and, for what stands still (a stop line, a
pedestrian, a standing car), a late constant-deceleration stop (`following.late_stop`), then
jerk-limited so the logged motion stays well inside NAVSIM's comfort bounds
(navsim_v2_metrics.md §1.3.8).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flowdrive_pipeline.geometry import PACIFICA
from flowdrive_pipeline.synth.map.roads import RoadNetwork
from flowdrive_pipeline.synth.traffic.fleet import FAR, LOOKAHEAD, Fleet, start_lane_change
from flowdrive_pipeline.synth.traffic.following import (
    DriverParams,
    lane_change_gaps,
    lane_change_safe,
)

# A careful driver behind moving cars: the two-second rule and braking early and gently
# (comfortable 1.5 m/s^2); 3 m behind a standing car. Behind a car slowing to a stop it keeps
# room rather than closing in at up to twice the car's speed (IDM with 1.5 s / 2.5 m / 2 m/s^2
# does), room a planner forecasting that car at constant velocity (navsim's PDM-Closed) then
# has for its forecast error (tests/synth/traffic/test_expert.py).
EGO_DRIVER = DriverParams(
    a_max=1.2,
    b_comf=1.5,
    b_max=3.5,
    headway=2.0,
    min_gap=3.0,
    a_lat=2.0,
    b_preview=0.8,
    clear_margin=0.5,
    clear_before_red=True,
    late_stops=True,
    stop_jerk=3.0,
)
JERK_UP = 1.5  # m/s^3 (HC bound: |lon jerk| < 4.13)
JERK_DOWN = EGO_DRIVER.stop_jerk
# The ego's stops (following.late_stop) take 2.2-2.8 m/s^2, drawn per log (HC allows 4.05), built
# up at JERK_DOWN: as in human logs its status shows nothing of a red light or a standing queue
# ahead until it brakes, so a planner must see them (the world's target: the ego-status MLP,
# blind to the world, falls well below PDM-Closed, which sees the stop; docs/world.md).
STOP_ONSET = (2.2, 2.8)  # m/s^2
EGO_FRONT = PACIFICA.front_length  # rear axle -> front bumper
EGO_REAR = PACIFICA.rear_length


@dataclass
class Expert:
    """The ego's intentions; its lateral manoeuvre state lives in the fleet (vehicle 0)."""

    rng: np.random.Generator
    target_connector: int = -1  # the connector the ego wants to take next
    lane_change_to: int = -1  # lane the ego should change to, -1 none
    a_prev: float = 0.0
    lane_changes: int = 0
    seen_lane: int = -1
    left_weight: float = 1.0  # weight of a left-turn connector (straight 0.8, right 1)
    overtook_from: int = -1  # the lane it last asked to leave for an overtake


def changing(fleet: Fleet) -> bool:
    return bool(fleet.lat0[0] != 0.0)


def choose_connector(
    network: RoadNetwork,
    lane_fid: int,
    rng: np.random.Generator,
    left_weight: float = 1.0,
    avoid: frozenset[int] = frozenset(),
) -> tuple[int, int]:
    """(connector, lane it starts from) among all connectors of the lane's roadblock, from
    lanes not in `avoid` (blocked ones) where the roadblock has another."""
    lane = network.segments[lane_fid]
    lanes = [f for f in network.roadblock_lanes[lane.group] if f not in avoid]
    lanes = lanes or network.roadblock_lanes[lane.group]
    options = [(c, fid) for fid in lanes for c in network.segments[fid].successors]
    # every lane of the roadblock alike, so the route asks for a lane change about half the time
    weights = np.array([_turn_weight(network, c, left_weight) for c, _ in options])
    k = int(rng.choice(len(options), p=weights / weights.sum()))
    return options[k]


def _turn_weight(network: RoadNetwork, connector: int, left_weight: float) -> float:
    """Straight 0.8, right 1, left 1 or `left_weight` where the turn crosses oncoming traffic."""
    conn = network.segments[connector]
    if conn.turn == "straight":
        return 0.8
    if conn.turn == "left" and (conn.arm + 2) % 4 in network.junctions[conn.junction].incoming:
        return left_weight
    return 1.0


def plan_from(network: RoadNetwork, first_connector: int, rng: np.random.Generator) -> list[int]:
    """A plan: the connector, its exit lane, then random connectors/lanes to LOOKAHEAD m."""
    plan = [first_connector, network.segments[first_connector].successors[0]]
    ahead = sum(network.segments[f].line.length for f in plan)
    while ahead < LOOKAHEAD:
        options = network.segments[plan[-1]].successors
        plan.append(options[int(rng.integers(len(options)))])
        ahead += network.segments[plan[-1]].line.length
    return plan


def on_new_lane(
    expert: Expert, fleet: Fleet, network: RoadNetwork, blocked: frozenset[int] = frozenset()
) -> None:
    """Pick the next connector when the ego enters a lane (from an unblocked lane where it can);
    ask for a lane change if the connector starts from the other lane."""
    lane_fid = int(fleet.seg[0])
    if network.segments[lane_fid].is_connector or lane_fid == expert.seen_lane:
        return
    expert.seen_lane = lane_fid
    connector, source = choose_connector(network, lane_fid, expert.rng, expert.left_weight, blocked)
    expert.target_connector = connector
    if source == lane_fid:
        fleet.plan[0] = plan_from(network, connector, expert.rng)
        expert.lane_change_to = -1
    else:
        own = network.segments[lane_fid].successors
        fleet.plan[0] = plan_from(network, own[int(expert.rng.integers(len(own)))], expert.rng)
        expert.lane_change_to = source


def avoid_blockage(
    expert: Expert, fleet: Fleet, network: RoadNetwork, blocked: frozenset[int]
) -> None:
    """A blockage appeared on the ego's lane after it chose: choose again, from the other lane."""
    lane_fid = int(fleet.seg[0])
    if lane_fid in blocked and not changing(fleet) and expert.lane_change_to < 0:
        expert.seen_lane = -1
        on_new_lane(expert, fleet, network, blocked)


def try_lane_change(
    expert: Expert,
    fleet: Fleet,
    network: RoadNetwork,
    occupied: dict[int, list[tuple[int, float]]],
    blockage_gap: float = FAR,
) -> None:
    """Start the requested lane change when gaps allow; give up close to the junction. Behind a
    blockage (`blockage_gap` m ahead) it may pull out slowly over a short distance."""
    if expert.lane_change_to < 0 or changing(fleet):
        return
    lane = network.segments[int(fleet.seg[0])]
    v = float(fleet.v[0])
    blocked = blockage_gap < FAR
    length = max(12.0, 3.5 * v) if blocked else max(30.0, 3.5 * v)
    room = lane.stop_s - fleet.s[0] - EGO_FRONT
    if room < length + 5.0:
        expert.lane_change_to = -1  # too late: keep the connector of the current lane
        return
    if (v < 3.0 and not blocked) or blockage_gap < 0.75 * length:
        return  # too slow to merge in flowing traffic / too close to the blockage to get out
    if not lane_change_safe(fleet, 0, expert.lane_change_to, network, occupied):
        return
    start_lane_change(fleet, 0, expert.lane_change_to, network, length)
    fleet.plan[0] = plan_from(network, expert.target_connector, expert.rng)
    expert.seen_lane = expert.lane_change_to
    expert.lane_change_to = -1
    expert.lane_changes += 1


OVERTAKE_REACH = 40.0  # m: a leader this close ...
OVERTAKE_SLOWER = 3.0  # m/s: ... and this much slower than the ego wants to drive is overtaken
OVERTAKE_GAIN = 20.0  # m: ... when the neighbouring lane is free this much further ahead


def consider_overtaking(
    expert: Expert,
    fleet: Fleet,
    network: RoadNetwork,
    occupied: dict[int, list[tuple[int, float]]],
    lead: tuple[float, float],
    v0: float,
    blocked: frozenset[int] = frozenset(),
) -> None:
    """Behind a slow moving leader (`lead`: its gap, its speed), ask for the neighbouring lane
    (once per lane; the route is chosen again from there): the ego changes lanes for its own
    reasons too, as drivers do, and no status tells when. Only into a lane that is better, free
    OVERTAKE_GAIN m further ahead: without it the ego zigzagged between two lanes of slow cars,
    a lane change every 3.5-4 s for a whole log (builder 12). Never into a `blocked` lane: that
    stranded the ego mid-change behind the blockage, where a lane change that does not move
    does not end."""
    lane = network.segments[int(fleet.seg[0])]
    lead_gap, lead_v = lead
    if expert.lane_change_to >= 0 or changing(fleet) or lane.is_connector:
        return
    if lane.fid == expert.overtook_from or lead_gap > OVERTAKE_REACH:
        return
    if not (1.0 < lead_v < v0 - OVERTAKE_SLOWER):
        return
    other = lane.left if lane.left is not None else lane.right
    if other is None or other in blocked:
        return
    if lane_change_gaps(fleet, 0, other, network, occupied)[0] < lead_gap + OVERTAKE_GAIN:
        return
    others = frozenset(network.roadblock_lanes[lane.group]) - {other}
    expert.target_connector, _ = choose_connector(
        network, lane.fid, expert.rng, expert.left_weight, avoid=others
    )
    expert.lane_change_to = other
    expert.overtook_from = lane.fid


def smooth_acceleration(expert: Expert, a_wanted: float, dt: float) -> float:
    """Jerk-limited, clamped acceleration command."""
    a = float(np.clip(a_wanted, expert.a_prev - JERK_DOWN * dt, expert.a_prev + JERK_UP * dt))
    a = float(np.clip(a, -EGO_DRIVER.b_max, EGO_DRIVER.a_max))
    expert.a_prev = a
    return a
