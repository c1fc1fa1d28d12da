"""Vehicles on lanes: IDM car following along their planned lane/connector sequence, lights.

Every vehicle (the ego is index 0) drives along a chain of segments (lane -> connector -> lane
...). Each step it brakes for the nearest obstacle on that chain: a vehicle ahead, a pedestrian
on it, or the stop line of a junction it may not enter. Intelligent Driver Model (Treiber et al.
2000) with nuPlan-like parameters (navsim reactive agents: headway 1.5 s, min gap 1 m, accel
1.0, decel 2.0; navsim_v2_metrics.md §2).

A vehicle may enter a junction when (a) its light stays non-red long enough for it to clear its
connector, (b) no vehicle of another approach is still crossing, (c) there is room after the
junction. It decides once, within its comfortable stopping distance ("commits"), so it neither
runs a red light nor brakes hard at a yellow one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flowdrive_pipeline.synth.roads import STOP_SETBACK, RoadNetwork
from flowdrive_pipeline.synth.signals import SignalPlan

DT = 0.1  # s, simulation step (10 Hz as navsim's scoring simulation)
LOOKAHEAD = 80.0  # m of planned path kept ahead of every vehicle
FAR = 1e3  # "no obstacle" gap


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


TRAFFIC_DRIVER = DriverParams()


@dataclass
class Fleet:
    """Parallel per-vehicle state; the reference point is on the lane centreline."""

    seg: np.ndarray  # (N,) segment fid
    s: np.ndarray  # (N,) station on the segment
    v: np.ndarray  # (N,) m/s
    a: np.ndarray  # (N,) m/s^2
    length: np.ndarray  # (N,)
    width: np.ndarray  # (N,)
    height: np.ndarray  # (N,)
    front: np.ndarray  # (N,) reference point -> front bumper
    rear: np.ndarray  # (N,) reference point -> rear bumper
    plan: list[list[int]] = field(default_factory=list)  # upcoming segments after `seg`
    committed: np.ndarray | None = None  # (N,) junction a vehicle committed to enter, -1 none
    commit_arm: np.ndarray | None = None  # (N,) the approach arm it enters from
    commit_conn: np.ndarray | None = None  # (N,) the connector it enters by

    def __post_init__(self) -> None:
        if self.committed is None:
            self.committed = np.full(len(self.seg), -1, dtype=np.int64)
        if self.commit_arm is None:
            self.commit_arm = np.full(len(self.seg), -1, dtype=np.int64)
        if self.commit_conn is None:
            self.commit_conn = np.full(len(self.seg), -1, dtype=np.int64)

    def __len__(self) -> int:
        return len(self.seg)


class SegmentTable:
    """All segment polylines concatenated on one increasing station axis, for vectorised
    pose lookups of many vehicles at once."""

    def __init__(self, network: RoadNetwork) -> None:
        fids = sorted(network.segments)
        self.base: dict[int, float] = {}
        self.length: dict[int, float] = {}
        rows, base = [], 0.0
        for fid in fids:
            line = network.segments[fid].line
            self.base[fid], self.length[fid] = base, line.length
            rows.append(np.column_stack([line.stations + base, line.points, line.headings]))
            base += line.length + 10.0  # a gap so segments never interpolate into each other
        table = np.concatenate(rows)  # (V, 4) station, x, y, heading
        self.stations, self.values = table[:, 0], table[:, 1:]

    def poses(self, fids: np.ndarray, s: np.ndarray) -> np.ndarray:
        """(N, 3) poses of vehicles at stations s (N,) on segments fids (N,)."""
        base = np.array([self.base[int(f)] for f in fids])
        length = np.array([self.length[int(f)] for f in fids])
        g = base + np.clip(s, 0.0, length)
        k = np.clip(np.searchsorted(self.stations, g, side="right") - 1, 0, len(self.stations) - 2)
        w = np.clip(
            (g - self.stations[k]) / np.maximum(self.stations[k + 1] - self.stations[k], 1e-12),
            0.0,
            1.0,
        )[:, None]
        return self.values[k] * (1.0 - w) + self.values[k + 1] * w


def path_chain(fleet: Fleet, i: int, network: RoadNetwork) -> list[tuple[int, float]]:
    """(segment fid, along-distance from vehicle i's reference point to the segment start)."""
    chain = [(int(fleet.seg[i]), -float(fleet.s[i]))]
    along = network.segments[int(fleet.seg[i])].line.length - float(fleet.s[i])
    for fid in fleet.plan[i]:
        chain.append((fid, along))
        along += network.segments[fid].line.length
    return chain


def extend_plan(
    fleet: Fleet,
    i: int,
    network: RoadNetwork,
    rng: np.random.Generator,
    lookahead: float = LOOKAHEAD,
) -> None:
    """Random successors until the plan reaches `lookahead` m past the current segment."""
    plan = fleet.plan[i]
    last = plan[-1] if plan else int(fleet.seg[i])
    ahead = sum(network.segments[f].line.length for f in plan)
    while ahead < lookahead:
        options = network.segments[last].successors
        last = options[int(rng.integers(len(options)))]
        plan.append(last)
        ahead += network.segments[last].line.length


def sample_chain(
    chain: list[tuple[int, float]], network: RoadNetwork, along: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses (K, 3), curvature (K,) and speed limits (K,) at along-distances (K,) ahead."""
    poses = np.zeros((len(along), 3))
    kappa = np.zeros(len(along))
    limit = np.zeros(len(along))
    done = np.zeros(len(along), dtype=bool)
    for fid, start in chain:
        seg = network.segments[fid]
        local = along - start
        m = ~done & (local >= 0.0) & (local <= seg.line.length)
        if m.any():
            poses[m] = seg.line.pose_at(local[m])
            kappa[m] = seg.line.curvature_at(local[m])
            limit[m] = seg.speed_limit
            done |= m
    last = network.segments[chain[-1][0]]
    poses[~done] = last.line.pose_at(last.line.length)
    limit[~done] = last.speed_limit
    return poses, kappa, limit


def _curve_speeds(network: RoadNetwork, fid: int, a_lat: float) -> tuple[np.ndarray, np.ndarray]:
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


_CURVE_CACHE: dict[tuple[str, int, float], tuple[np.ndarray, np.ndarray]] = {}


def desired_speed(
    chain: list[tuple[int, float]], network: RoadNetwork, p: DriverParams, horizon: float = 60.0
) -> float:
    """Lowest speed limit / curve speed ahead, reachable with `b_preview` braking (m/s)."""
    best = np.inf
    for fid, start in chain:
        if start > horizon:
            break
        st, v_allow = _curve_speeds(network, fid, p.a_lat)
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
    fleet: Fleet, chains: list[list[tuple[int, float]]], only: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(N,) bumper-to-bumper gap to the nearest vehicle ahead on each chain, and its speed
    (just for vehicle `only` when given)."""
    gap = np.full(len(fleet), FAR)
    speed = np.zeros(len(fleet))
    on_segment: dict[int, list[int]] = {}
    for j, f in enumerate(fleet.seg.tolist()):
        on_segment.setdefault(f, []).append(j)
    for i, chain in enumerate(chains):
        if only is not None and i != only:
            continue
        for fid, off in chain:
            best = FAR
            for j in on_segment.get(fid, ()):
                along = off + fleet.s[j]
                if j == i or along <= 0.0:
                    continue
                g = along - fleet.rear[j] - fleet.front[i]
                if g < gap[i]:
                    gap[i], speed[i] = g, fleet.v[j]
                best = min(best, g)
            if best < FAR:
                break  # the nearest segment with a vehicle holds the leader
    return gap, speed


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
        v_turn = float(np.min(_curve_speeds(network, fid, p.a_lat)[1]))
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
) -> bool:
    """A yielding (left) turn: any vehicle within 70 m heading for a crossing connector on green."""
    crossing = network.conflicts[view.connector]
    for j, f in enumerate(fleet.seg.tolist()):
        seg = network.segments[f]
        if j == i or seg.is_connector or seg.junction != view.junction or not fleet.plan[j]:
            continue
        if (
            fleet.plan[j][0] in crossing
            and seg.line.length - fleet.s[j] < 70.0
            and not plans[view.junction].is_red(seg.arm, t)
        ):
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
) -> bool:
    """Light long enough non-red to clear the connector, no crossing vehicle in the junction
    (nor oncoming, for a left turn), and room after the junction."""
    time_needed = travel_time(
        max(view.clear_distance, 0.0), float(fleet.v[i]), p.a_max, view.connector_speed
    )
    if plans[view.junction].time_to_red(view.arm, t) < time_needed + p.clear_margin:
        return False
    if occupied_connectors(fleet, network, view.junction, i) & network.conflicts[view.connector]:
        return False
    if network.segments[view.connector].turn == "left" and oncoming_traffic(
        fleet, network, i, view, plans, t
    ):
        return False
    return gap_after > view.clear_distance - fleet.front[i] + fleet.length[i] + 2.0


def signal_gap(
    fleet: Fleet,
    i: int,
    view: JunctionView | None,
    gap_after: float,
    plans: list[SignalPlan],
    t: float,
    p: DriverParams,
    network: RoadNetwork,
) -> float:
    """Gap to the stop line when vehicle i must stop there, else FAR; updates commitment."""
    if view is None or view.stop_gap < -0.5 or fleet.committed[i] == view.junction:
        return FAR
    go = may_enter(fleet, i, view, gap_after, plans, t, p, network)
    v = float(fleet.v[i])
    commit_distance = v * v / (2.0 * 1.5) + 2.0
    if go and view.stop_gap <= commit_distance:
        fleet.committed[i] = view.junction
        fleet.commit_arm[i] = view.arm
        fleet.commit_conn[i] = view.connector
        return FAR
    return view.stop_gap if not go else FAR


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


def advance(fleet: Fleet, network: RoadNetwork, dt: float = DT) -> None:
    """Integrate speed and station; step onto the next planned segment at a segment end."""
    fleet.v = np.maximum(fleet.v + fleet.a * dt, 0.0)
    fleet.s = fleet.s + fleet.v * dt
    for i in range(len(fleet)):
        while fleet.s[i] > network.segments[int(fleet.seg[i])].line.length and fleet.plan[i]:
            fleet.s[i] -= network.segments[int(fleet.seg[i])].line.length
            fleet.seg[i] = fleet.plan[i].pop(0)
