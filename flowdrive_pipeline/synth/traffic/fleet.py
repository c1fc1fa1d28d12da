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

from dataclasses import dataclass, field, replace
from functools import cache

import numpy as np

from flowdrive_pipeline.synth.map.roads import JUNCTION_HALF, LANE_WIDTH, STOP_SETBACK, RoadNetwork
from flowdrive_pipeline.synth.map.signals import ALL_RED_S, SignalPlan

DT = 0.1  # s, simulation step (10 Hz as navsim's scoring simulation)
LOOKAHEAD = 80.0  # m of planned path kept ahead of every vehicle
FAR = 1e3  # "no obstacle" gap
# A lane changer still blocks its old lane until it has covered this share of the lateral move
# (3.5 m lanes: 0.7 leaves ~2.45 m between centres, two half-widths and a margin).
OLD_LANE_RELEASE = 0.7
HANG_BACK = 7.0  # m, extra standstill gap behind a vehicle that will not move (room to pull out)
BOX_SLACK = 2.0  # s of the next phase a vehicle that entered before red may still need
# Left turns accept a gap in oncoming traffic when the oncoming vehicle reaches the junction
# this long after the turner has cleared its connector (follow-up time; HCM's critical gap for a
# left turn from a major road is ~4.1 s, here it is the clearing time + 2 s, longer).
FOLLOW_UP = 2.0
DRIVING_OFF = 3.0  # m/s: a leader this fast beyond the junction will make room
EXPERT_DRIVING_OFF = 5.0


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
    # lateral manoeuvres (lane changes, pulling out of a parking strip): quintic in distance
    lat0: np.ndarray | None = None  # (N,) offset from the lane centre at the start (m, left +)
    lat_travel: np.ndarray | None = None  # (N,) distance driven since the start
    lat_length: np.ndarray | None = None  # (N,) distance over which the offset goes to 0
    old_lane: np.ndarray | None = None  # (N,) lane being left, -1 none
    # scenario state (synth/traffic/scenarios/)
    hold_until: np.ndarray | None = None  # (N,) stands still until this time (s)
    brake: np.ndarray | None = None  # (N,) forced deceleration (m/s^2) while brake_until > t
    brake_until: np.ndarray | None = None  # (N,)
    blocker: np.ndarray | None = None  # (N,) never moves (broken-down car, cone zone)
    parked: np.ndarray | None = None  # (N,) in a parking strip, not yet on its lane
    kind: np.ndarray | None = None  # (N,) 0 car, 1 cone zone (logged as cones)
    v0_scale: np.ndarray | None = None  # (N,) desired speed / speed limit
    stop_onset: np.ndarray | None = None  # (N,) m/s^2 of its stops (NaN: its driver's b_stop)
    stopping: np.ndarray | None = None  # (N,) braking for a fixed point (latched, `late_stop`)
    stop_room: np.ndarray | None = None  # (N,) last step's room to that point

    _DEFAULTS = {
        "committed": (-1, np.int64),
        "commit_arm": (-1, np.int64),
        "commit_conn": (-1, np.int64),
        "lat0": (0.0, np.float64),
        "lat_travel": (0.0, np.float64),
        "lat_length": (1.0, np.float64),
        "old_lane": (-1, np.int64),
        "hold_until": (-np.inf, np.float64),
        "brake": (0.0, np.float64),
        "brake_until": (-np.inf, np.float64),
        "blocker": (False, bool),
        "parked": (False, bool),
        "kind": (0, np.int64),
        "v0_scale": (1.0, np.float64),
        "stop_onset": (np.nan, np.float64),
        "stopping": (False, bool),
        "stop_room": (FAR, np.float64),
    }

    def __post_init__(self) -> None:
        for name, (value, dtype) in self._DEFAULTS.items():
            if getattr(self, name) is None:
                setattr(self, name, np.full(len(self.seg), value, dtype=dtype))

    def __len__(self) -> int:
        return len(self.seg)

    def append(
        self, seg: int, s: float, v: float, dims: tuple[float, float, float], **state: object
    ) -> int:
        """Add a vehicle (box centre reference) with optional per-vehicle state; its index."""
        row = {
            "seg": seg,
            "s": s,
            "v": v,
            "a": 0.0,
            "length": dims[0],
            "width": dims[1],
            "height": dims[2],
            "front": dims[0] / 2.0,
            "rear": dims[0] / 2.0,
        }
        for name in (*row, *self._DEFAULTS):
            if name not in row:
                row[name] = state.get(name, self._DEFAULTS[name][0])
            column = getattr(self, name)
            setattr(self, name, np.append(column, np.array([row[name]], dtype=column.dtype)))
        self.plan.append(list(state.get("plan", [])))  # type: ignore[arg-type]
        return len(self) - 1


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


def quintic_progress(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(share of the lateral move done, its derivative in tau) for tau in [0, 1]."""
    tau = np.clip(tau, 0.0, 1.0)
    q = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    dq = 30 * tau**2 - 60 * tau**3 + 30 * tau**4
    return q, dq


def lateral_offsets(fleet: Fleet) -> tuple[np.ndarray, np.ndarray]:
    """(N,) lateral offsets from the lane centre (m, left +) and d offset / d station."""
    q, dq = quintic_progress(fleet.lat_travel / fleet.lat_length)
    return fleet.lat0 * (1.0 - q), -fleet.lat0 * dq / fleet.lat_length


def update_lateral(fleet: Fleet, dt: float = DT) -> None:
    """Advance every lateral manoeuvre by the distance driven; finished ones end."""
    moving = fleet.lat0 != 0.0
    fleet.lat_travel = np.where(moving, fleet.lat_travel + fleet.v * dt, 0.0)
    done = moving & (fleet.lat_travel >= fleet.lat_length)
    fleet.lat0[done] = 0.0
    fleet.old_lane[done] = -1


def station_on(network: RoadNetwork, s: float, from_lane: int, to_lane: int) -> float:
    """The station on a parallel lane of the same roadblock (lengths differ on curves)."""
    return s * network.segments[to_lane].line.length / network.segments[from_lane].line.length


def start_lane_change(
    fleet: Fleet, i: int, target: int, network: RoadNetwork, length: float
) -> None:
    """Vehicle i moves onto the neighbouring lane `target` now, offset back to where it is."""
    lane = network.segments[int(fleet.seg[i])]
    fleet.lat0[i] = LANE_WIDTH if target == lane.right else -LANE_WIDTH
    fleet.lat_travel[i], fleet.lat_length[i], fleet.old_lane[i] = 0.0, length, lane.fid
    fleet.s[i] = station_on(network, float(fleet.s[i]), lane.fid, target)
    fleet.seg[i] = target
    fleet.plan[i] = []


def immovable(fleet: Fleet, t: float, within: float = 3.0) -> np.ndarray:
    """(N,) vehicles that will not move soon: blockers, and cars held for > `within` s more."""
    return fleet.blocker | (fleet.hold_until > t + within)


def occupancy(fleet: Fleet, network: RoadNetwork) -> dict[int, list[tuple[int, float]]]:
    """segment fid -> (vehicle, station) of every vehicle on it, lane changers also on their old
    lane until OLD_LANE_RELEASE of the move; vehicles still in a parking strip are on none."""
    q, _ = quintic_progress(fleet.lat_travel / fleet.lat_length)
    out: dict[int, list[tuple[int, float]]] = {}
    for j, (f, sj) in enumerate(zip(fleet.seg.tolist(), fleet.s.tolist(), strict=True)):
        if fleet.parked[j]:
            continue
        out.setdefault(f, []).append((j, sj))
        old = int(fleet.old_lane[j])
        if old >= 0 and q[j] < OLD_LANE_RELEASE:
            out.setdefault(old, []).append((j, station_on(network, sj, f, old)))
    return out


def path_chain(fleet: Fleet, i: int, network: RoadNetwork) -> list[tuple[int, float]]:
    """(segment fid, along-distance from vehicle i's reference point to the segment start)."""
    chain = [(int(fleet.seg[i]), -float(fleet.s[i]))]
    along = network.segments[int(fleet.seg[i])].line.length - float(fleet.s[i])
    for fid in fleet.plan[i]:
        chain.append((fid, along))
        along += network.segments[fid].line.length
    return chain


# Turn choice of traffic at a junction (urban counts run ~60-70 % straight): left turners wait
# for oncoming gaps in the inner lane, so a uniform choice (half of that lane turning left)
# would queue it behind them most of each green.
TURN_WEIGHTS = {"straight": 3.0, "right": 1.0, "left": 1.0}


def extend_plan(
    fleet: Fleet,
    i: int,
    network: RoadNetwork,
    rng: np.random.Generator,
    lookahead: float = LOOKAHEAD,
) -> None:
    """Successors (connectors weighted by TURN_WEIGHTS) until the plan reaches `lookahead` m
    past the current segment."""
    plan = fleet.plan[i]
    last = plan[-1] if plan else int(fleet.seg[i])
    ahead = sum(network.segments[f].line.length for f in plan)
    while ahead < lookahead:
        last = choose_successor(network, last, rng)
        plan.append(last)
        ahead += network.segments[last].line.length


def choose_successor(network: RoadNetwork, fid: int, rng: np.random.Generator) -> int:
    options = network.segments[fid].successors
    if len(options) == 1:
        return options[0]
    w = np.array([TURN_WEIGHTS.get(network.segments[c].turn, 1.0) for c in options])
    return options[int(rng.choice(len(options), p=w / w.sum()))]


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
