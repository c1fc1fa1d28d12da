"""Car following: the driver model (IDM, Treiber et al. 2000), desired speeds from limits and
curves, late constant-deceleration stops, and the gaps to leaders and on a neighbouring lane.

Each step a vehicle brakes for the nearest obstacle on its chain of segments: a vehicle ahead, a
pedestrian on it, or the stop line of a junction it may not enter (synth/traffic/junctions.py).
nuPlan-like parameters (navsim reactive agents: headway 1.5 s, min gap 1 m, accel 1.0, decel
2.0; navsim_v2_metrics.md §2).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cache

import numpy as np

from flowdrive_pipeline.synth.map.roads import RoadNetwork
from flowdrive_pipeline.synth.traffic.fleet import FAR, Fleet, sample_chain, station_on

HANG_BACK = 7.0  # m, extra standstill gap behind a vehicle that will not move (room to pull out)


@dataclass(frozen=True)
class DriverParams:
    a_max: float = 1.0  # m/s^2
    b_comf: float = 2.0  # m/s^2, IDM comfortable deceleration
    b_max: float = 4.0  # m/s^2, hard clamp
    headway: float = 1.5  # s
    min_gap: float = 2.0  # m, standstill gap
    a_lat: float = 2.5  # m/s^2, lateral acceleration allowed in curves
    b_preview: float = 1.0  # m/s^2, deceleration planned ahead of curves
    clear_margin: float = 0.5  # s, light must stay non-red this much longer than needed
    # The expert clears its connector before red (navsim's TLC fails any overlap of the ego with
    # a red connector); traffic, as drivers do, enters before red and clears the box in the
    # all-red gap or the first seconds of the next phase (whose vehicles wait while a connector
    # they cross is occupied: `occupied_connectors`).
    clear_before_red: bool = False
    b_stop: float = 2.0  # m/s^2: IDM's comfortable deceleration for stop lines and pedestrians,
    # or with `late_stops` the constant deceleration of every stop (`late_stop`'s onset)
    late_stops: bool = False
    stop_jerk: float = np.inf  # m/s^3 the deceleration builds up at (the expert's jerk limit)


@cache
def _at_stops(p: DriverParams) -> DriverParams:
    """IDM's parameters for a fixed stopping point (a stop line, a pedestrian)."""
    return replace(p, b_comf=p.b_stop)


TRAFFIC_DRIVER = DriverParams()
# With `late_stops` a driver approaches what stands still (a stop line, a pedestrian, a standing
# car) at its speed and stops with one firm, constant deceleration, rather than IDM's gentle
# braking from 60-80 m out (`late_stop`): the expert does, so its status shows nothing of a red
# light or a standing queue ahead until it brakes. (Traffic doing the same changed neither
# PDM-Closed's rear-end collisions nor the ego-status MLP's score on a seed-1 world: IDM kept.)
STANDING = 0.5  # m/s: a leader slower than this is a fixed point to stop behind
STOP_MARGIN = 1.0  # m short of a stop line or a pedestrian's reach (min_gap behind a car)


_CURVE_CACHE: dict[tuple[str, int, float], tuple[np.ndarray, np.ndarray]] = {}


def curve_speeds(network: RoadNetwork, fid: int, a_lat: float) -> tuple[np.ndarray, np.ndarray]:
    """(stations, allowed speeds) every 2 m of a segment: limit and sqrt(a_lat / |kappa|)."""
    key = (network.location, fid, a_lat)  # fids repeat across maps
    cached = _CURVE_CACHE.get(key)
    if cached is None:
        seg = network.segments[fid]
        st = seg.line.stations[::4]
        kappa = np.abs(seg.line.curvature[::4])
        cached = (st, np.minimum(seg.speed_limit, np.sqrt(a_lat / np.maximum(kappa, 1e-4))))
        _CURVE_CACHE[key] = cached
    return cached


def desired_speed(
    chain: list[tuple[int, float]], network: RoadNetwork, p: DriverParams, horizon: float = 60.0
) -> float:
    """Lowest speed limit / curve speed ahead, reachable with `b_preview` braking (m/s)."""
    best = np.inf
    for fid, start in chain:
        if start > horizon:
            break
        st, v_allow = curve_speeds(network, fid, p.a_lat)
        along = start + st
        m = (along >= 0.0) & (along <= horizon)
        if m.any():
            best = min(best, float(np.min(np.sqrt(v_allow[m] ** 2 + 2.0 * p.b_preview * along[m]))))
    return best


def idm_acceleration(v: float, v0: float, gap: float, dv: float, p: DriverParams) -> float:
    """IDM: a_max [1 - (v/v0)^4 - (s*/s)^2], s* = s0 + v T + v dv / (2 sqrt(a b))."""
    v0 = max(v0, 0.1)
    s_star = p.min_gap + max(0.0, v * p.headway + v * dv / (2.0 * np.sqrt(p.a_max * p.b_comf)))
    gap = max(gap, 0.1)
    return p.a_max * (1.0 - (v / v0) ** 4 - (s_star / gap) ** 2)


def late_stop(
    v: float, room: float, onset: float, build_up: float, stopping: bool, last_room: float
) -> tuple[float, bool]:
    """(acceleration bound, stopping) for a fixed point `room` m ahead (its margin taken off):
    none (inf) until stopping there takes `onset` m/s^2, counting `build_up` s for the
    deceleration to build; from then on the constant deceleration v^2 / (2 room), latched
    (`stopping`) until the point goes or moves away (a light turns green, a queue drives off)."""
    if room >= FAR / 2 or room > last_room + 2.0:
        stopping = False
    if room <= 0.1:
        return (-np.inf if v > 0.0 else 0.0), True
    needed_late = v * v / (2.0 * max(room - 0.5 * v * build_up, 0.1))
    if not stopping and needed_late < onset:
        return np.inf, False
    return -v * v / (2.0 * room), True


def following_acceleration(
    fleet: Fleet, i: int, v0: float, lead_gap: float, lead_v: float, stop_gap: float,
    p: DriverParams,
) -> float:
    """Vehicle i's wanted acceleration: IDM behind its leader and for `stop_gap` (a stop line or
    a pedestrian, m from the front bumper); with `p.late_stops`, IDM behind a moving leader and
    `late_stop` behind a standing one and for `stop_gap`."""
    v = float(fleet.v[i])
    if not p.late_stops:
        a = idm_acceleration(v, v0, lead_gap, v - lead_v, p)
        return min(a, idm_acceleration(v, v0, stop_gap, v, _at_stops(p)))
    fixed = stop_gap - STOP_MARGIN
    if lead_v < STANDING:
        fixed = min(fixed, lead_gap - p.min_gap)
        a = idm_acceleration(v, v0, FAR, 0.0, p)  # free road up to the stop
    else:
        a = idm_acceleration(v, v0, lead_gap, v - lead_v, p)
    onset = p.b_stop if np.isnan(fleet.stop_onset[i]) else float(fleet.stop_onset[i])
    bound, stopping = late_stop(
        v, fixed, onset, onset / p.stop_jerk, bool(fleet.stopping[i]), float(fleet.stop_room[i])
    )
    fleet.stopping[i], fleet.stop_room[i] = stopping, fixed
    return min(a, bound)


def travel_time(distance: float, v0: float, a: float, v_max: float) -> float:
    """Time to cover `distance` from speed v0 accelerating at `a` up to `v_max`."""
    v_max = max(v_max, 0.5)
    if v0 >= v_max:
        return distance / v_max
    d_acc = (v_max**2 - v0**2) / (2.0 * a)
    if distance <= d_acc:
        return (-v0 + np.sqrt(v0**2 + 2.0 * a * distance)) / a
    return (v_max - v0) / a + (distance - d_acc) / v_max


def leader_gaps(
    fleet: Fleet,
    chains: list[list[tuple[int, float]]],
    occupied: dict[int, list[tuple[int, float]]],
    only: int | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(N,) bumper-to-bumper gap to the nearest vehicle ahead on each chain, its speed and its
    index (-1 none); just for vehicle `only` when given."""
    gap = np.full(len(fleet), FAR)
    speed = np.zeros(len(fleet))
    leader = np.full(len(fleet), -1, dtype=np.int64)
    for i, chain in enumerate(chains):
        if only is not None and i != only:
            continue
        for fid, off in chain:
            best = FAR
            for j, sj in occupied.get(fid, ()):
                along = off + sj
                if j == i or along <= 0.0:
                    continue
                g = along - fleet.rear[j] - fleet.front[i]
                if g < gap[i]:
                    gap[i], speed[i], leader[i] = g, fleet.v[j], j
                best = min(best, g)
            if best < FAR:
                break  # the nearest segment with a vehicle holds the leader
    return gap, speed, leader


def lane_change_gaps(
    fleet: Fleet,
    i: int,
    target: int,
    network: RoadNetwork,
    occupied: dict[int, list[tuple[int, float]]],
) -> tuple[float, float, float, int]:
    """Room on lane `target` for vehicle i moved there: (gap ahead, gap behind, speed of the
    vehicle behind, its index -1 none); vehicles on connectors into the lane count too."""
    s_t = station_on(network, float(fleet.s[i]), int(fleet.seg[i]), target)
    ahead, behind, v_behind, j_behind = FAR, FAR, 0.0, -1
    entries = [(j, sj) for j, sj in occupied.get(target, ())]
    for pred in network.segments[target].predecessors:
        length = network.segments[pred].line.length
        entries += [(j, sj - length) for j, sj in occupied.get(pred, ())]
    for j, sj in entries:
        if j == i:
            continue
        if sj >= s_t:
            ahead = min(ahead, sj - fleet.rear[j] - (s_t + fleet.front[i]))
        else:
            g = (s_t - fleet.rear[i]) - (sj + fleet.front[j])
            if g < behind:
                behind, v_behind, j_behind = g, float(fleet.v[j]), j
    return ahead, behind, v_behind, j_behind


def lane_change_safe(
    fleet: Fleet, i: int, target: int, network: RoadNetwork, occupied: dict
) -> bool:
    """Gaps on the target lane a driver accepts: 1 s ahead, 1.5 s behind plus the closing speed."""
    v = float(fleet.v[i])
    ahead, behind, v_b, _ = lane_change_gaps(fleet, i, target, network, occupied)
    return ahead >= max(8.0, 1.0 * v + 3.0) and behind >= max(
        10.0, 1.5 * v_b + 3.0 + 2.0 * max(v_b - v, 0.0)
    )


def pedestrian_gap(
    chain: list[tuple[int, float]],
    network: RoadNetwork,
    peds_xy: np.ndarray,
    half_width: float,
    front: float,
) -> float:
    """Gap from the front bumper to the first pedestrian within reach of the path ahead."""
    if len(peds_xy) == 0:
        return FAR
    along = np.arange(0.0, 40.0, 1.0)  # (K,)
    poses, _, _ = sample_chain(chain, network, along)
    dist = np.linalg.norm(poses[:, None, :2] - peds_xy[None], axis=-1)  # (K, P)
    hit = np.flatnonzero((dist < half_width + 1.0).any(axis=1) & (along > 0.0))
    return float(along[hit[0]] - front - 1.0) if len(hit) else FAR
