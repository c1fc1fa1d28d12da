"""Jaywalkers: a pedestrian at the kerb or between two parked cars ahead crosses the whole road,
stepping out when the ego can still stop comfortably; drivers brake for where one will be."""

from __future__ import annotations

import numpy as np

from flowdrive_pipeline.synth.map.polyline import Polyline, resample
from flowdrive_pipeline.synth.map.roads import (
    KERB_HALF,
    LANE_WIDTH,
    PARKING_WIDTH,
    ROAD_HALF,
    SIDEWALK_WIDTH,
)
from flowdrive_pipeline.synth.traffic.agents import CAR_SIZE, JAYWALKER, Pedestrians, StaticObjects
from flowdrive_pipeline.synth.traffic.expert import EGO_DRIVER, EGO_FRONT
from flowdrive_pipeline.synth.traffic.fleet import Fleet, station_on
from flowdrive_pipeline.synth.traffic.scenarios.state import (
    Jaywalker,
    SimState,
    ego_along,
    ego_stop_distance,
    route_lane_point,
    stop_distance,
    strip_free,
)

ANTICIPATE = 2.5  # s: drivers brake for where a walking jaywalker will be this soon


def place_jaywalker(sim: SimState) -> bool:
    """A pedestrian at the kerb (or between two parked cars) ahead, to cross the whole road."""
    point = route_lane_point(sim, 25.0, 35.0)
    if point is None:
        return False
    lane, s = point
    network, rng = sim.network, sim.rng
    inner = network.roadblock_lanes[network.segments[lane].group][0]
    x, y, h = network.segments[inner].line.pose_at(station_on(network, s, lane, inner))
    left = np.array([-np.sin(h), np.cos(h)])
    along = np.array([np.cos(h), np.sin(h)])
    divider = np.array([x, y]) + LANE_WIDTH / 2 * left
    occluded = bool(rng.random() < sim.rates.occluded_share)
    side = -1.0 if occluded or rng.random() < 0.7 else 1.0  # the ego's kerb side mostly
    kerb = KERB_HALF + SIDEWALK_WIDTH / 3
    start = divider + side * ((ROAD_HALF + PARKING_WIDTH / 2) if occluded else kerb) * left
    end = divider - side * kerb * left
    cars = [divider - (ROAD_HALF + PARKING_WIDTH / 2) * left + d * along for d in (-3.2, 3.2)]
    # where it crosses the far parking strip: a car parked there stands in its way (builder 14
    # walked a pedestrian of seed 0's second log through one; occluded ones skip _line_clear)
    far = divider - side * (ROAD_HALF + PARKING_WIDTH / 2) * left
    if not all(strip_free(sim, p, 5.5) for p in (start, far, *cars)):
        return False
    if not occluded and not _line_clear(sim.statics, start, end, 3.0):
        return False
    if occluded:
        boxes = [[*c, CAR_SIZE[2] / 2, *CAR_SIZE, h] for c in cars]
        sim.statics = sim.statics.plus(np.array(boxes), ["vehicle", "vehicle"])
    line = Polyline(resample(np.stack([start, end])))
    k = sim.peds.add(line, JAYWALKER, float(rng.uniform(1.3, 1.7)))
    s_inner = station_on(network, s, lane, inner)
    group = network.segments[lane].group
    walker = Jaywalker(k, divider, float(np.linalg.norm(divider - start)), group, inner, s_inner)
    sim.jaywalkers.append(walker)
    return True


def _line_clear(statics: StaticObjects, a: np.ndarray, b: np.ndarray, clear: float) -> bool:
    if not len(statics.boxes):
        return True
    d = b - a
    u = np.clip(((statics.boxes[:, :2] - a) @ d) / (d @ d), 0.0, 1.0)
    nearest = a + u[:, None] * d
    return bool(np.all(np.linalg.norm(statics.boxes[:, :2] - nearest, axis=1) >= clear))


def crossing_safe(
    sim: SimState,
    poses: np.ndarray,
    point: np.ndarray,
    skip_ego: bool,
    walker: tuple[np.ndarray, float] | None = None,
) -> bool:
    """No vehicle on the crossing, and every moving one approaching it can stop before it
    (3 m/s^2 after 0.8 s, 4 m margin). With `walker` (where the pedestrian stands, its speed),
    a moving vehicle half past the crossing whose rear clears it before the pedestrian reaches
    its path does not count (`_passes_first`): pedestrians step out right behind a passing car
    (in builder 13, 55 % of the cars that held a jaywalker at the kerb during its moment were
    on the crossing; 20 logs)."""
    fleet = sim.fleet  # rows beyond len(poses) were added this step, far away
    heading = np.stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])], -1)  # (N, 2)
    normal = np.stack([-heading[:, 1], heading[:, 0]], -1)
    rel = point - poses[:, :2]
    x = np.einsum("nd,nd->n", rel, heading)
    y = np.einsum("nd,nd->n", rel, normal)
    for j in np.flatnonzero((np.abs(y) < KERB_HALF + 2.0) & (x > -fleet.rear - 1.0) & (x < 90.0)):
        if (skip_ego and j == 0) or fleet.parked[j]:
            continue
        v = float(fleet.v[j])
        if walker is not None and _passes_first(fleet, poses, j, x[j], walker):
            continue
        if x[j] < fleet.front[j] + 1.0:
            return False  # on the crossing
        if v > 0.5 and x[j] - fleet.front[j] < stop_distance(v, 3.0, 0.8) + 4.0:
            return False
    return True


PASS_MARGIN = 1.0  # s between a passing car's rear and the pedestrian reaching its path


def _lateral_distance(point: np.ndarray, pose: np.ndarray) -> float:
    """Distance of a (2,) point from the line through a (3,) pose along its heading."""
    return abs(float((point - pose[:2]) @ np.array([-np.sin(pose[2]), np.cos(pose[2])])))


def _passes_first(
    fleet: Fleet, poses: np.ndarray, j: int, x: float, walker: tuple[np.ndarray, float]
) -> bool:
    """Vehicle j, its reference point `x` m before the crossing, is past it before the walker
    reaches its side. Only once its reference point is past (x < 0): until then the walker is
    in its path ahead, it brakes for it (following.pedestrian_gap) and stopped on the crossing,
    into the walker's way (14 pedestrian-vehicle overlaps on 40 logs when any car that would
    pass in time counted)."""
    v = float(fleet.v[j])
    if x >= 0.0 or v <= 0.5:
        return False
    start, speed = walker
    pose = poses[j]
    lateral = _lateral_distance(start, pose)
    reach = max(lateral - fleet.width[j] / 2 - 0.5, 0.0) / speed  # s to the vehicle's side
    clear = (x + fleet.rear[j] + 1.0) / v  # s until its rear is past
    return clear + PASS_MARGIN < reach


def step_jaywalkers(sim: SimState, poses: np.ndarray) -> None:
    """Start a waiting jaywalker when the ego can still stop comfortably for it (or once the
    ego is past, when the road is clear); pause at the divider until the far lanes are safe."""
    peds = sim.peds
    for jw in sim.jaywalkers:
        k = jw.ped
        if peds.crosswalk[k] != JAYWALKER:
            continue
        if peds.s[k] <= 0.0 and not peds.walking[k]:
            walker = (sim.peds.lines[k].points[0], float(peds.speed[k]))
            if _ego_moment(sim, poses, jw) and crossing_safe(sim, poses, jw.point, True, walker):
                peds.walking[k] = True
                sim.count("jaywalker:steps_out")
            continue
        if peds.s[k] >= jw.divider_s and not jw.cleared:  # on the divider: between both sides
            ok = crossing_safe(sim, poses, jw.point, False)
            peds.walking[k], jw.cleared = ok, ok
            if not ok:
                peds.s[k] = jw.divider_s


def anticipated_jaywalkers(peds: Pedestrians) -> np.ndarray:
    """(M, 2) where each walking jaywalker will be over the next ANTICIPATE s (0.5 s steps):
    a driver brakes for a pedestrian walking into the road before it reaches its lane."""
    ahead = np.arange(0.5, ANTICIPATE + 1e-6, 0.5)  # (H,) s
    points = []
    for k in np.flatnonzero(peds.walking & (peds.crosswalk == JAYWALKER)):
        line = peds.lines[k]
        s = np.clip(peds.s[k] + peds.direction[k] * peds.speed[k] * ahead, 0.0, line.length)
        points.append(line.pose_at(s)[:, :2])  # (H, 2)
    return np.concatenate(points) if points else np.zeros((0, 2))


def on_road_pedestrians(peds: Pedestrians) -> np.ndarray:
    """(P,) pedestrians vehicles must not hit: walking ones, and jaywalkers standing on the
    divider."""
    return peds.walking | ((peds.crosswalk == JAYWALKER) & (peds.s > 0.0))


def _ego_moment(sim: SimState, poses: np.ndarray, jw: Jaywalker) -> bool:
    """The ego is where stepping out now makes it stop comfortably, or it is past (or its path
    no longer crosses here) and the road is clear."""
    fleet, network = sim.fleet, sim.network
    along = ego_along(sim, jw.inner, jw.inner_s)
    if along is None or along - EGO_FRONT < -5.0:
        return crossing_safe(sim, poses, jw.point, False)
    lane = int(fleet.seg[0]) if network.segments[int(fleet.seg[0])].group == jw.roadblock else -1
    lane = lane if lane >= 0 else jw.inner
    start = sim.peds.lines[jw.ped].points[0]
    pose = network.segments[lane].line.pose_at(station_on(network, jw.inner_s, jw.inner, lane))
    lateral = _lateral_distance(start, pose)
    d = along - EGO_FRONT
    # until the ego sees the pedestrian coming (anticipated_jaywalkers) it may speed up (the
    # worst case)
    speed = float(sim.peds.speed[jw.ped])
    reach = max(lateral - 2.2 - speed * ANTICIPATE, 0.0) / speed
    travel, v = _accelerated(float(fleet.v[0]), reach)
    room = d - travel  # front bumper to the crossing when the pedestrian enters the path
    stop = ego_stop_distance(v)
    return stop + 4.0 <= room <= stop + 1.5 * v + 10.0


def _accelerated(v: float, duration: float) -> tuple[float, float]:
    """(distance, final speed) of the expert accelerating at its a_max up to the limit."""
    from flowdrive_pipeline.synth.map.roads import SPEED_LIMIT

    a = EGO_DRIVER.a_max
    t_up = max(min((SPEED_LIMIT - v) / a, duration), 0.0)
    v_end = v + a * t_up
    return v * t_up + 0.5 * a * t_up * t_up + v_end * (duration - t_up), v_end
