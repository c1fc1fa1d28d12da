"""Where a log starts: the world's densities, the ego's start (before a green or, on a red
start, a light about to turn red) and the traffic spawned around it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flowdrive_pipeline.synth.map.roads import RoadNetwork
from flowdrive_pipeline.synth.map.signals import SignalPlan
from flowdrive_pipeline.synth.traffic import expert as ex
from flowdrive_pipeline.synth.traffic.fleet import Fleet
from flowdrive_pipeline.synth.traffic.scenarios.state import CAR_DIMENSIONS


@dataclass(frozen=True)
class WorldParams:
    warmup_s: float = 6.0
    tail_s: float = 6.0  # simulated after the last frame, for the route
    vehicles_per_lane_km: float = 7.0
    walkers: int = 14
    crossers: int = 10
    parked: int = 14
    static_objects: int = 8


# A red start's light turns red this long (s) before the ego would arrive at cruise speed: it
# sees the red from 50-100 m while its status still says cruise (an ego-status planner runs it;
# navsim's PDM-Closed, seeing the red connector, stops). Before, the light turned red as it
# arrived, and at yellow a planner seeing the current state only cannot tell stop from go. With
# 4-9 s the yellow still came within PDM-Closed's 4 s reach in some scenes, and it drove on into
# the red: its TLC was 0.983 / 0.975 on seed-1 / seed-3 worlds; 0.998 / 0.991 with 6-11 s.
RED_BEFORE_ARRIVAL = (6.0, 11.0)


def red_before_arrival(plan: SignalPlan, arm: int, arrival: float) -> bool:
    """The approach turns red RED_BEFORE_ARRIVAL s before `arrival` and is still red 8 s after."""
    early, late = RED_BEFORE_ARRIVAL
    turns_red = 0.0 < plan.time_to_red(arm, arrival - late) <= late - early
    return turns_red and plan.is_red(arm, arrival + 8.0)


def ego_start(
    network: RoadNetwork,
    params: WorldParams,
    rng: np.random.Generator,
    plans: list[SignalPlan],
    red: bool = False,
) -> tuple[int, float]:
    """(lane, station) of the ego: 60-140 m before a stop line that it reaches, at ~9 m/s after
    the warm-up, on green with >= 6 s to spare, so a log of 30 s sees it cross a junction
    rather than wait out a red (a junction's approach is green only ~39 % of its cycle); with
    `red`, 60-200 m before one whose light turns red 6-11 s before it would arrive
    (`red_before_arrival`) and stays red: it drives on towards a red light in view (50-100 m
    out), then has to stop."""
    lanes = [lane for lane in network.lanes if lane.stop_s > 150.0]
    # a red start's window is ~5 s of a 69 s cycle and may not exist in a town's plans: then
    # the ego starts as for green
    for attempt in range(450 if red else 50):
        lane = lanes[int(rng.integers(len(lanes)))]
        far = min(lane.stop_s - 5.0, 200.0) if red else 140.0  # red: a wider window
        ahead = float(rng.uniform(60.0, far))
        arrival = params.warmup_s + ahead / 9.0
        plan = plans[lane.junction]
        if red and attempt < 400:
            if red_before_arrival(plan, lane.arm, arrival):
                break
        elif plan.time_to_red(lane.arm, arrival) >= 6.0:
            break
    return lane.fid, lane.stop_s - ahead


def spawn_fleet(
    network: RoadNetwork,
    params: WorldParams,
    rng: np.random.Generator,
    plans: list[SignalPlan] | None = None,
    red_start: bool = False,
) -> Fleet:
    """Traffic at `vehicles_per_lane_km`, with the ego (index 0) first when `plans` are given:
    40 m kept clear around it on its roadblock; on a red start (`ego_start`) also its lane up
    to the stop line, so the ego itself meets the light, not a queue."""
    lanes = network.lanes
    total_km = sum(l.line.length for l in lanes) / 1000.0
    n = 1 + int(params.vehicles_per_lane_km * total_km)
    seg: list[int] = []
    s: list[float] = []
    if plans is not None:
        first, pos = ego_start(network, params, rng, plans, red_start)
        seg.append(first)
        s.append(pos)
    for _ in range(n * 5):
        if len(seg) == n:
            break
        lane = lanes[int(rng.integers(len(lanes)))]
        pos = float(rng.uniform(5.0, 30.0) if not seg else rng.uniform(5.0, lane.stop_s - 8.0))
        crowded = any(f == lane.fid and abs(pos - p) < 12.0 for f, p in zip(seg, s, strict=True))
        if seg:  # keep 40 m clear around the ego (index 0) on its roadblock
            ego_lane = network.segments[seg[0]]
            near_ego = lane.group == ego_lane.group and abs(pos - s[0]) < 40.0
            ahead_of_ego = red_start and lane.fid == seg[0] and pos > s[0]
            crowded = crowded or near_ego or ahead_of_ego
        if not crowded:
            seg.append(lane.fid)
            s.append(pos)
    m = len(seg)
    dims = np.array([CAR_DIMENSIONS[int(i)] for i in rng.integers(len(CAR_DIMENSIONS), size=m)])
    dims[0] = (ex.PACIFICA.length, ex.PACIFICA.width, ex.PACIFICA.height)
    front, rear = dims[:, 0] / 2.0, dims[:, 0] / 2.0
    front[0], rear[0] = ex.EGO_FRONT, ex.EGO_REAR
    v = rng.uniform(3.0, 8.0, m)
    return Fleet(
        np.array(seg),
        np.array(s),
        v,
        np.zeros(m),
        dims[:, 0],
        dims[:, 1],
        dims[:, 2],
        front,
        rear,
        [[] for _ in range(m)],
    )
