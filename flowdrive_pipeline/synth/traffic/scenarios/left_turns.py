"""Unprotected left turns: an oncoming car timed so the ego turns in the gap in front of it."""

from __future__ import annotations

import numpy as np

from flowdrive_pipeline.synth.map.roads import JUNCTION_HALF
from flowdrive_pipeline.synth.traffic.expert import EGO_DRIVER
from flowdrive_pipeline.synth.traffic.fleet import path_chain
from flowdrive_pipeline.synth.traffic.following import travel_time
from flowdrive_pipeline.synth.traffic.junctions import FOLLOW_UP, next_junction
from flowdrive_pipeline.synth.traffic.scenarios.state import (
    SPAWN_CLEAR,
    SimState,
    car_dims,
    lane_free,
)


def serve_left_turn(sim: SimState, occupied: dict) -> None:
    """An oncoming car for the ego's unprotected left turn: the moment the ego commits to the
    turn (it has accepted the gap), a car on the opposite approach (>= SPAWN_CLEAR m away)
    going straight at a steady 5-11 m/s, placed to reach the ego's path 1-4 s after the ego's
    clearing time + junctions.FOLLOW_UP, so the ego turns in front of it while it comes."""
    fleet, network, expert = sim.fleet, sim.network, sim.expert
    conn_fid = expert.target_connector
    if conn_fid < 0 or conn_fid in sim.served_lefts:
        return
    conn = network.segments[conn_fid]
    lane = network.segments[int(fleet.seg[0])]
    if conn.turn != "left" or lane.is_connector or int(fleet.commit_conn[0]) != conn_fid:
        return
    view = next_junction(fleet, 0, path_chain(fleet, 0, network), network, EGO_DRIVER)
    if view is None or view.connector != conn_fid:
        return
    sim.served_lefts.add(conn_fid)
    lanes = network.junctions[conn.junction].incoming.get((conn.arm + 2) % 4, [])
    if not lanes or sim.rng.random() >= sim.rates.oncoming_share:
        return
    clear = travel_time(
        view.clear_distance, float(fleet.v[0]), EGO_DRIVER.a_max, view.connector_speed
    )
    arrive = clear + FOLLOW_UP + float(sim.rng.uniform(1.0, 4.0))
    fid = lanes[int(sim.rng.integers(len(lanes)))]
    opp = network.segments[fid]
    straight = [c for c in opp.successors if network.segments[c].turn == "straight"]
    # its front reaches the ego's path about half-way into the box (as junctions.oncoming_traffic);
    # slower on a short approach, so that it starts on it
    reach = opp.line.length - 7.5 + JUNCTION_HALF / 2
    v = min(float(sim.rng.uniform(7.0, 11.0)), reach / arrive)
    s = opp.line.length - (v * arrive - JUNCTION_HALF / 2) - 2.5
    if v < 5.0:
        return
    ego_xy = lane.line.pose_at(float(fleet.s[0]))[:2]
    if not straight or s < 5.0 or np.linalg.norm(opp.line.pose_at(s)[:2] - ego_xy) < SPAWN_CLEAR:
        return
    if not lane_free(sim, occupied, fid, s, 15.0):
        return
    sim.count("oncoming:car")
    fleet.append(fid, s, v, car_dims(sim.rng), v0_scale=v / opp.speed_limit, plan=straight[:1])
