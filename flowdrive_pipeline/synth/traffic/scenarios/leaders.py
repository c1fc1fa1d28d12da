"""Vehicles ahead of the ego: a neighbouring-lane car cutting in, a leader braking hard, and the
slow car placed for either when none is near."""

from __future__ import annotations

import numpy as np

from flowdrive_pipeline.synth.traffic.expert import EGO_FRONT
from flowdrive_pipeline.synth.traffic.fleet import path_chain, start_lane_change, station_on
from flowdrive_pipeline.synth.traffic.following import lane_change_gaps, leader_gaps
from flowdrive_pipeline.synth.traffic.scenarios.state import (
    SPAWN_CLEAR,
    SimState,
    car_dims,
    ego_stop_distance,
    free_to_manoeuvre,
    lane_free,
)


def place_slow_car(sim: SimState, occupied: dict, neighbour: bool) -> int:
    """A slow car for the ego to catch up with, in the lane it will drive (or the one beside
    it): at the start of the simulation 25-50 m ahead of it; later only once the ego is in a
    junction, on its exit lane >= SPAWN_CLEAR m away. Its index, -1 when not now."""
    fleet, network, rng = sim.fleet, sim.network, sim.rng
    seg = network.segments[int(fleet.seg[0])]
    if sim.t == 0.0:
        return _place_escort(sim, occupied, neighbour)
    if seg.is_connector:
        lane = seg.successors[0]
        ego_xy = seg.line.pose_at(float(fleet.s[0]))[:2]
        line = network.segments[lane].line
        far = np.linalg.norm(line.points - ego_xy, axis=1) >= SPAWN_CLEAR
        if not far.any():
            return -1
        s = float(line.stations[int(np.argmax(far))]) + float(rng.uniform(0.0, 10.0))
    else:
        return -1
    target = network.segments[lane]
    if neighbour:
        other = target.right if target.right is not None else target.left
        if other is None:
            return -1
        s, lane = station_on(network, s, lane, other), other
        target = network.segments[lane]
    if s > target.stop_s - 60.0 or not lane_free(sim, occupied, lane, s, 20.0):
        return -1
    scale = float(rng.uniform(0.33, 0.45))
    v = scale * target.speed_limit
    return fleet.append(lane, s, v, car_dims(rng), v0_scale=scale)


def _place_escort(sim: SimState, occupied: dict, neighbour: bool) -> int:
    """At the start (unlogged): a car driving with the ego a little ahead of it, in its lane (to
    brake later) or in the lane beside it (to cut in later)."""
    fleet, network, rng = sim.fleet, sim.network, sim.rng
    seg = network.segments[int(fleet.seg[0])]
    lane = seg.fid
    if neighbour:
        lane = seg.right if seg.right is not None else seg.left
        if lane is None:
            return -1
    elif sim.red_start:
        return -1  # it would only lead the ego into a stop at the red light
    dims = car_dims(rng)
    s = station_on(network, float(fleet.s[0]), seg.fid, lane)
    if neighbour:  # close to the ego's pace, so it is still a little ahead when cut-ins start
        s += EGO_FRONT + float(rng.uniform(15.0, 25.0)) + dims[0] / 2
        scale = 0.97
    else:
        s += EGO_FRONT + float(rng.uniform(18.0, 28.0)) + dims[0] / 2
        scale = 0.9  # a leader a little slower than the limit
    # a leader to brake later must still be >= 25 m before the stop line (try_lead_brake) when
    # braking may start, else it would only lead the ego to a stop at the junction
    room = 60.0 if neighbour else 25.0 + sim.active_from * float(fleet.v[0]) + 20.0
    if not 0.0 <= s <= network.segments[lane].stop_s - room:
        return -1
    if not lane_free(sim, occupied, lane, s, 12.0):
        return -1
    return fleet.append(lane, s, float(fleet.v[0]), dims, v0_scale=scale)


def try_cut_in(sim: SimState, occupied: dict) -> bool:
    """A neighbouring-lane vehicle a little ahead of the ego moves into the ego's lane now if
    the ego can absorb it (gap >= its 0.5 s + braking away the speed difference at 2 m/s^2)."""
    fleet, network = sim.fleet, sim.network
    lane = network.segments[int(fleet.seg[0])]
    v_e = float(fleet.v[0])
    if lane.is_connector or fleet.lat0[0] != 0.0 or v_e < 3.0:
        return False
    for other in (lane.left, lane.right):
        if other is None:
            continue
        for j, sj in occupied.get(other, ()):
            if not free_to_manoeuvre(fleet, j) or fleet.seg[j] != other:
                continue
            v_j = float(fleet.v[j])
            gap = (
                station_on(network, sj, other, lane.fid)
                - fleet.rear[j]
                - (float(fleet.s[0]) + EGO_FRONT)
            )
            dv = max(v_e - v_j, 0.0)
            need = max(5.0, 0.5 * v_e) + dv * dv / 4.0 + 0.8 * dv
            length = max(15.0, 2.5 * v_j)
            room = network.segments[other].stop_s - sj
            if not (need <= gap <= need + 20.0) or room < length + 5.0 or v_j < 2.0:
                continue
            ahead, _, _, _ = lane_change_gaps(fleet, j, lane.fid, network, occupied)
            if ahead < max(6.0, 0.8 * v_j + 2.0):
                continue
            start_lane_change(fleet, j, lane.fid, network, length)
            fleet.v0_scale[j] = max(float(fleet.v0_scale[j]), 1.0)  # it wanted the faster lane
            return True
    return False


def try_lead_brake(sim: SimState, occupied: dict) -> bool:
    """The ego's leader brakes hard now if the ego can stop behind it even if it stops dead."""
    fleet, network = sim.fleet, sim.network
    chains = [path_chain(fleet, 0, network)] + [[] for _ in range(len(fleet) - 1)]
    gaps, _, lead = leader_gaps(fleet, chains, occupied, only=0)
    j, gap = int(lead[0]), float(gaps[0])
    if j < 0 or not free_to_manoeuvre(fleet, j) or fleet.hold_until[j] > sim.t:
        return False
    seg = network.segments[int(fleet.seg[j])]
    v_e, v_j = float(fleet.v[0]), float(fleet.v[j])
    if seg.is_connector or seg.stop_s - fleet.s[j] < 25.0 or v_j < 4.0:
        return False
    if not max(6.0, 0.8 * v_e) <= gap <= 35.0:
        return False
    decel = float(sim.rng.uniform(4.5, 6.5))
    v_end = v_j * float(sim.rng.uniform(0.0, 0.3))
    if ego_stop_distance(v_e) + 3.0 > gap + v_j * v_j / (2.0 * decel):
        return False
    fleet.brake[j] = decel
    fleet.brake_until[j] = sim.t + (v_j - v_end) / decel
    if v_end < 0.5:
        fleet.hold_until[j] = fleet.brake_until[j] + float(sim.rng.uniform(1.0, 3.0))
    fleet.v0_scale[j] = 1.0
    return True
