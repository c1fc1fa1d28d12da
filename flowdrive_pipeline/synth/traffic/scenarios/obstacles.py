"""Obstacles on the ego's path: blocked lanes (cone zones, broken-down and double-parked cars)
and parked cars pulling out of a parking strip."""

from __future__ import annotations

import numpy as np

from flowdrive_pipeline.synth.traffic.expert import EGO_FRONT
from flowdrive_pipeline.synth.traffic.fleet import immovable, station_on
from flowdrive_pipeline.synth.traffic.following import lane_change_gaps
from flowdrive_pipeline.synth.traffic.scenarios.state import (
    STRIP_OFFSET,
    SimState,
    car_dims,
    ego_along,
    lane_free,
    route_lane_point,
    stop_distance,
    strip_free,
)


def place_blockage(sim: SimState, occupied: dict) -> bool:
    point = route_lane_point(sim, 30.0, 45.0)
    if point is None:
        return False
    lane, s = point
    network, fleet, rng = sim.network, sim.fleet, sim.rng
    kind = str(rng.choice(["cones", "broken_down", "double_parked"], p=[0.35, 0.25, 0.4]))
    if kind == "double_parked":  # next to the parked cars: the outer lane
        outer = network.roadblock_lanes[network.segments[lane].group][-1]
        s, lane = station_on(network, s, lane, outer), outer
    if not lane_free(sim, occupied, lane, s, 25.0) or not _road_stays_open(sim, lane):
        return False
    if kind == "cones":
        fleet.append(lane, s, 0.0, (10.0, 2.6, 1.0), kind=1, blocker=True)
    elif kind == "broken_down":
        fleet.append(lane, s, 0.0, car_dims(rng), blocker=True)
    else:
        hold = sim.t + float(rng.uniform(10.0, 30.0))
        fleet.append(lane, s, 0.0, car_dims(rng), hold_until=hold, lat0=-0.4, lat_length=8.0)
    return True


def _road_stays_open(sim: SimState, lane: int) -> bool:
    """No other lane of the lane's roadblock holds a blockage. Two blockages side by side closed
    the road, and everyone behind them stood for the rest of the log (5 of 54 blockages on a
    40-log world, builder 12); 62 m apart in two lanes they still stranded the ego, which
    cannot weave between them."""
    fleet, network = sim.fleet, sim.network
    others = set(network.roadblock_lanes[network.segments[lane].group]) - {lane}
    still = immovable(fleet, sim.t, within=0.0) & ~fleet.parked
    return not any(int(fleet.seg[j]) in others for j in np.flatnonzero(still))


def blocked_lanes(sim: SimState) -> frozenset[int]:
    """Lanes with a vehicle that will not move, ahead of the ego where the ego is on them."""
    fleet = sim.fleet
    still = immovable(fleet, sim.t)
    out = set()
    for j in np.flatnonzero(still & ~fleet.parked):
        lane = int(fleet.seg[j])
        if lane == int(fleet.seg[0]) and fleet.s[j] < fleet.s[0]:
            continue
        out.add(lane)
    return frozenset(out)


def place_parked_exit(sim: SimState) -> bool:
    """A car parked in the strip beside the outer lane ahead, to pull out later."""
    point = route_lane_point(sim, 25.0, 35.0)
    if point is None:
        return False
    lane, s = point
    network = sim.network
    outer = network.roadblock_lanes[network.segments[lane].group][-1]
    s = station_on(network, s, lane, outer)
    x, y, h = network.segments[outer].line.pose_at(s)
    spot = np.array([x, y]) - STRIP_OFFSET * np.array([-np.sin(h), np.cos(h)])
    if not strip_free(sim, spot, 6.5):
        return False
    j = sim.fleet.append(
        outer,
        s,
        0.0,
        car_dims(sim.rng),
        parked=True,
        hold_until=np.inf,
        lat0=-STRIP_OFFSET,
        lat_length=10.0,
    )
    sim.exits.append(j)
    return True


def release_exits(sim: SimState, poses: np.ndarray, occupied: dict) -> None:
    """Parked cars pull out 10-60 m (along its path) ahead of the ego, or once it is past,
    when the vehicle behind on the lane can stop comfortably (2.5 m/s^2, 1 s reaction, 6 m
    margin) and the lane ahead is free for 8 m."""
    fleet = sim.fleet
    for j in list(sim.exits):
        if j >= len(poses):
            continue  # placed this step
        lane = int(fleet.seg[j])
        along = ego_along(sim, lane, float(fleet.s[j]))
        if along is not None and not 10.0 <= along - EGO_FRONT <= 60.0 and along > 0.0:
            continue  # pull out in front of the ego (or once it is past)
        ahead, behind, v_b, _ = lane_change_gaps(fleet, j, lane, sim.network, occupied)
        if ahead < 8.0 or behind < stop_distance(v_b, 2.5, 1.0) + 6.0:
            continue
        fleet.parked[j], fleet.hold_until[j] = False, -np.inf
        sim.exits.remove(j)
        sim.count("carpark_exit:pulls_out")
