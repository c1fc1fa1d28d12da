"""Vehicles on lanes: the fleet's per-vehicle state, the segment chains they plan to drive, their
lateral manoeuvres (lane changes, pulling out of a parking strip) and the integration step.

Every vehicle (the ego is index 0) drives along a chain of segments (lane -> connector -> lane
...): how it accelerates is synth/traffic/following.py, when it may enter a junction
synth/traffic/junctions.py.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flowdrive_pipeline.synth.map.roads import LANE_WIDTH, RoadNetwork

DT = 0.1  # s, simulation step (10 Hz as navsim's scoring simulation)
LOOKAHEAD = 80.0  # m of planned path kept ahead of every vehicle
FAR = 1e3  # "no obstacle" gap
# A lane changer still blocks its old lane until it has covered this share of the lateral move
# (3.5 m lanes: 0.7 leaves ~2.45 m between centres, two half-widths and a margin).
OLD_LANE_RELEASE = 0.7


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


def advance(fleet: Fleet, network: RoadNetwork, dt: float = DT) -> None:
    """Integrate speed and station; step onto the next planned segment at a segment end."""
    fleet.v = np.maximum(fleet.v + fleet.a * dt, 0.0)
    fleet.s = fleet.s + fleet.v * dt
    for i in range(len(fleet)):
        while fleet.s[i] > network.segments[int(fleet.seg[i])].line.length and fleet.plan[i]:
            fleet.s[i] -= network.segments[int(fleet.seg[i])].line.length
            fleet.seg[i] = fleet.plan[i].pop(0)
