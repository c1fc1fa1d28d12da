"""Interactive scenarios made to happen around the expert ego, at configured rates.

    sim = SimState(network, fleet, peds, statics, expert, plans, ScenarioRates(), rng)
    direct_scenarios(sim, poses, occupied)      # every 10 Hz step, before the accelerations

Each kind is *armed* at random (a Poisson rate per minute of driving), then made to happen where
the ego will meet it. Whatever is added appears >= `SPAWN_CLEAR` m from the ego, beyond the
sensors' and annotations' reach, so nothing pops into view:
- `cut_in`: a vehicle of the neighbouring lane moves into the ego's lane a little ahead of it
  (closer when it is as fast as the ego, further when slower); when none is near, a slow car is
  placed ahead in the neighbouring lane for the ego to catch up with.
- `lead_brake`: the ego's leader brakes at 4.5-6.5 m/s^2 to (almost) a stop, only where the ego
  can still stop behind it; when it has no leader, a slow one is placed ahead.
- `jaywalker`: a pedestrian crosses the road mid-block ahead of the ego, stepping out when the
  ego can still stop comfortably (right behind a car passing first, as people do);
  `occluded_share` of them wait between two parked cars.
  Drivers brake for where a walking jaywalker will be `ANTICIPATE` s on, so it steps out
  20-60 m ahead of the ego, inside the annotated 60 m while still hidden.
- `blocked_lane`: a cone zone, a broken-down car or a double-parked car (leaves after 10-30 s)
  in the ego's lane ahead; the ego changes lanes around it or waits behind.
- `carpark_exit`: a car parked in the parking strip (a carpark area) ahead pulls out into the
  lane when the gap to the vehicle behind allows it.
- unprotected left turns: the ego picks left turns `left_weight` times as often as a right turn
  and gets an oncoming car, timed so the ego turns in the gap in front of it, in
  `oncoming_share` of them.
Traffic also changes lanes at random (`traffic_lane_changes` per vehicle-minute) and to get past
a blockage. Every scripted manoeuvre checks that the vehicles around can stop in time; the tags
(synth/output/tags.py) record what the log then shows.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flowdrive_pipeline.geometry import global_to_local
from flowdrive_pipeline.synth.map.polyline import Polyline, resample
from flowdrive_pipeline.synth.map.roads import (
    JUNCTION_HALF,
    KERB_HALF,
    LANE_WIDTH,
    PARKING_WIDTH,
    ROAD_HALF,
    SIDEWALK_WIDTH,
    RoadNetwork,
)
from flowdrive_pipeline.synth.map.signals import SignalPlan
from flowdrive_pipeline.synth.traffic.agents import CAR_SIZE, JAYWALKER, Pedestrians, StaticObjects
from flowdrive_pipeline.synth.traffic.expert import EGO_DRIVER, EGO_FRONT, Expert
from flowdrive_pipeline.synth.traffic.fleet import (
    DT,
    Fleet,
    immovable,
    path_chain,
    start_lane_change,
    station_on,
)
from flowdrive_pipeline.synth.traffic.following import (
    lane_change_gaps,
    lane_change_safe,
    leader_gaps,
    travel_time,
)
from flowdrive_pipeline.synth.traffic.junctions import FOLLOW_UP, next_junction

SPAWN_CLEAR = 85.0  # m from the ego: beyond the rendered (80 m) and annotated (60 m) radius
SPAWN_ALONG = (88.0, 130.0)  # m along the ego's planned path where things are placed
START_ALONG = (65.0, 170.0)  # ... at the start (before the unlogged warm-up: nothing to see yet)
START_MINUTES = 0.5  # the start places each kind with probability rate x this
ARM_TIMEOUT = 30.0  # s an armed cut-in / lead brake waits for its moment
COOLDOWN = 6.0  # s between two scenarios of one kind
HELPER_REACH = 100.0  # m ahead of the ego beyond which a slow car placed for a scenario is let go
ANTICIPATE = 2.5  # s: drivers brake for where a walking jaywalker will be this soon
STRIP_OFFSET = LANE_WIDTH / 2 + PARKING_WIDTH / 2  # outer lane centre -> parking strip centre
START_SHARE = 0.8  # logs that start with a cut-in or lead-brake car near the ego
KINDS = ("cut_in", "lead_brake", "jaywalker", "blocked_lane", "carpark_exit")

# (length, width, height) m of the parked and moving cars the world spawns
CAR_DIMENSIONS = ((4.2, 1.8, 1.5), (4.8, 1.95, 1.7), (5.2, 2.05, 1.9))


@dataclass(frozen=True)
class ScenarioRates:
    """How often each scenario is set up (per minute of simulated driving)."""

    cut_in: float = 4.0
    lead_brake: float = 2.4
    jaywalker: float = 3.5
    occluded_share: float = 0.95  # jaywalkers stepping out from between parked cars
    blocked_lane: float = 1.5
    carpark_exit: float = 2.0
    left_weight: float = 5.0  # ego's left-turn connector weight (straight 0.8, right 1)
    oncoming_share: float = 1.0  # ego left turns that get oncoming traffic
    traffic_lane_changes: float = 0.5  # per traffic vehicle and minute
    red_start: float = 0.25  # logs whose ego meets its first light on red (world.ego_start)

    def validate(self) -> None:
        from flowdrive_pipeline.errors import ConfigError

        for name, value in vars(self).items():
            if value < 0:
                raise ConfigError(f"synth scenario rate {name} must be >= 0, got {value}")
        for name in ("occluded_share", "oncoming_share", "red_start"):
            if getattr(self, name) > 1.0:
                raise ConfigError(f"synth {name} must be in [0, 1], got {getattr(self, name)}")


@dataclass
class Jaywalker:
    ped: int  # index into Pedestrians
    point: np.ndarray  # (2,) where the crossing meets the road's divider
    divider_s: float  # station of the divider on the walking line
    roadblock: int  # the roadblock it crosses (towards the ego's side first)
    inner: int  # that roadblock's inner lane and the crossing's station on it
    inner_s: float
    cleared: bool = False  # past the divider's check


@dataclass
class SimState:
    network: RoadNetwork
    fleet: Fleet
    peds: Pedestrians
    statics: StaticObjects
    expert: Expert
    plans: list[SignalPlan]
    rates: ScenarioRates
    rng: np.random.Generator
    t: float = 0.0
    active_from: float = 0.0  # s: cut-ins and hard braking only from here (the logged part)
    red_start: bool = False  # the ego meets its first light on red: nothing placed ahead of it
    armed: dict[str, float] = field(default_factory=dict)  # kind -> time armed
    next_arm: dict[str, float] = field(default_factory=dict)  # kind -> earliest next arming
    helper: dict[str, int] = field(default_factory=dict)  # kind -> slow car placed for it
    jaywalkers: list[Jaywalker] = field(default_factory=list)
    exits: list[int] = field(default_factory=list)  # parked fleet cars waiting to pull out
    served_lefts: set[int] = field(default_factory=set)
    events: dict[str, int] = field(default_factory=dict)  # what was set up, by kind
    timeline: list[tuple[float, str]] = field(default_factory=list)  # (t, event)

    def count(self, event: str) -> None:
        self.events[event] = self.events.get(event, 0) + 1
        self.timeline.append((round(self.t, 1), event))


def _stop_distance(v: float, decel: float, reaction: float) -> float:
    return v * v / (2.0 * decel) + v * reaction


# --------------------------------------------------------------------------- placement
def route_lane_point(
    sim: SimState, start_margin: float = 25.0, end_margin: float = 40.0
) -> tuple[int, float] | None:
    """(lane, station) on the ego's planned path SPAWN_ALONG m ahead, away from its ends and
    >= SPAWN_CLEAR m from the ego; None when the plan has no such lane stretch."""
    fleet, network = sim.fleet, sim.network
    chain = path_chain(fleet, 0, network)
    ego_xy = network.segments[int(fleet.seg[0])].line.pose_at(float(fleet.s[0]))[:2]
    along_range, clear = (START_ALONG, 0.0) if sim.t == 0.0 else (SPAWN_ALONG, SPAWN_CLEAR)
    # the ego's lane and the exit lane of its next connector: further on, its route may change
    first_connector = next(
        (k for k, (f, _) in enumerate(chain) if network.segments[f].is_connector), len(chain)
    )
    chain = chain[: first_connector + 2]
    options = []
    for along in np.arange(*along_range, 3.0):
        for fid, start in chain:
            seg = network.segments[fid]
            s = along - start
            if seg.is_connector or not 0.0 <= s <= seg.line.length:
                continue
            if start_margin <= s <= seg.stop_s - end_margin:
                xy = seg.line.pose_at(s)[:2]
                if np.linalg.norm(xy - ego_xy) >= clear:
                    options.append((fid, float(s)))
            break
    if not options:
        return None
    return options[int(sim.rng.integers(len(options)))]


def lane_free(sim: SimState, occupied: dict, lane: int, s: float, clear: float = 15.0) -> bool:
    return all(abs(sj - s) >= clear for _, sj in occupied.get(lane, ()))


def _car_dims(rng: np.random.Generator) -> tuple[float, float, float]:
    return CAR_DIMENSIONS[int(rng.integers(len(CAR_DIMENSIONS)))]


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
    return fleet.append(lane, s, v, _car_dims(rng), v0_scale=scale)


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
    dims = _car_dims(rng)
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


def ego_stop_distance(v: float, dt: float = 0.05) -> float:
    """Distance the expert needs to stop from speed v and zero acceleration: its jerk limit
    (JERK_DOWN) down to 3.0 m/s^2 (its clamp is 3.5), after one 0.1 s step."""
    from flowdrive_pipeline.synth.traffic.expert import JERK_DOWN

    d, a = v * 0.1, 0.0
    while v > 0.0:
        a = max(a - JERK_DOWN * dt, -3.0)
        d += max(v * dt + 0.5 * a * dt * dt, 0.0)
        v += a * dt
    return d


# --------------------------------------------------------------------------- cut-in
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
            if not _free_to_manoeuvre(fleet, j) or fleet.seg[j] != other:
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


def _free_to_manoeuvre(fleet: Fleet, j: int) -> bool:
    return bool(
        j != 0
        and fleet.kind[j] == 0
        and not fleet.parked[j]
        and not fleet.blocker[j]
        and fleet.lat0[j] == 0.0
        and fleet.committed[j] < 0
    )


# --------------------------------------------------------------------------- lead brake
def try_lead_brake(sim: SimState, occupied: dict) -> bool:
    """The ego's leader brakes hard now if the ego can stop behind it even if it stops dead."""
    fleet, network = sim.fleet, sim.network
    chains = [path_chain(fleet, 0, network)] + [[] for _ in range(len(fleet) - 1)]
    gaps, _, lead = leader_gaps(fleet, chains, occupied, only=0)
    j, gap = int(lead[0]), float(gaps[0])
    if j < 0 or not _free_to_manoeuvre(fleet, j) or fleet.hold_until[j] > sim.t:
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


# --------------------------------------------------------------------------- blocked lane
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
        fleet.append(lane, s, 0.0, _car_dims(rng), blocker=True)
    else:
        hold = sim.t + float(rng.uniform(10.0, 30.0))
        fleet.append(lane, s, 0.0, _car_dims(rng), hold_until=hold, lat0=-0.4, lat_length=8.0)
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


# --------------------------------------------------------------------------- carpark exit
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
    if not _strip_free(sim, spot, 6.5):
        return False
    j = sim.fleet.append(
        outer,
        s,
        0.0,
        _car_dims(sim.rng),
        parked=True,
        hold_until=np.inf,
        lat0=-STRIP_OFFSET,
        lat_length=10.0,
    )
    sim.exits.append(j)
    return True


def _strip_free(sim: SimState, xy: np.ndarray, clear: float) -> bool:
    statics = sim.statics.boxes[:, :2]
    if len(statics) and np.min(np.linalg.norm(statics - xy, axis=1)) < clear:
        return False
    for j in sim.exits:
        seg = sim.network.segments[int(sim.fleet.seg[j])]
        x, y, h = seg.line.pose_at(float(sim.fleet.s[j]))
        other = np.array([x + STRIP_OFFSET * np.sin(h), y - STRIP_OFFSET * np.cos(h)])
        if np.linalg.norm(other - xy) < clear:
            return False
    return all(np.linalg.norm(w.point - xy) > 12.0 for w in sim.jaywalkers)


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
        if ahead < 8.0 or behind < _stop_distance(v_b, 2.5, 1.0) + 6.0:
            continue
        fleet.parked[j], fleet.hold_until[j] = False, -np.inf
        sim.exits.remove(j)
        sim.count("carpark_exit:pulls_out")


def ego_along(sim: SimState, lane: int, s: float) -> float | None:
    """Distance along the ego's planned path from its reference point to station s of `lane`
    (or the same place on a parallel lane of its roadblock); None when off its path."""
    network = sim.network
    group = network.segments[lane].group
    for fid, start in path_chain(sim.fleet, 0, network):
        if network.segments[fid].group == group:
            return start + station_on(network, s, lane, fid)
    return None


# --------------------------------------------------------------------------- jaywalkers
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
    if not all(_strip_free(sim, p, 5.5) for p in (start, far, *cars)):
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
        if v > 0.5 and x[j] - fleet.front[j] < _stop_distance(v, 3.0, 0.8) + 4.0:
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
    from flowdrive_pipeline.synth.traffic.expert import EGO_DRIVER

    a = EGO_DRIVER.a_max
    t_up = max(min((SPEED_LIMIT - v) / a, duration), 0.0)
    v_end = v + a * t_up
    return v * t_up + 0.5 * a * t_up * t_up + v_end * (duration - t_up), v_end


# --------------------------------------------------------------------------- left turns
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
    fleet.append(fid, s, v, _car_dims(sim.rng), v0_scale=v / opp.speed_limit, plan=straight[:1])


# --------------------------------------------------------------------------- traffic
def traffic_lane_changes(sim: SimState, occupied: dict, gaps: np.ndarray, lead: np.ndarray) -> None:
    """Traffic changes lanes at random, and to get past a vehicle that will not move."""
    fleet, network = sim.fleet, sim.network
    still = immovable(fleet, sim.t)
    whim = sim.rng.random(len(fleet)) < sim.rates.traffic_lane_changes * DT / 60.0
    for i in range(1, len(fleet)):
        blocked = bool(lead[i] >= 0 and still[lead[i]] and gaps[i] < 40.0)
        if not (blocked or whim[i]) or not _free_to_manoeuvre(fleet, i):
            continue
        if not blocked and i in sim.helper.values():
            continue  # a car placed for a scenario keeps its lane
        if fleet.hold_until[i] > sim.t:
            continue
        lane = network.segments[int(fleet.seg[i])]
        targets = [f for f in (lane.left, lane.right) if f is not None]
        v = float(fleet.v[i])
        if lane.is_connector or not targets or (not blocked and v < 4.0):
            continue
        length = max(12.0, 3.5 * v) if blocked else max(30.0, 3.0 * v)
        if lane.stop_s - fleet.s[i] < length + 10.0 or (blocked and gaps[i] < 0.75 * length):
            continue
        target = targets[int(sim.rng.integers(len(targets)))]
        if _blocked_ahead(sim, i, target, still):
            continue
        if lane_change_safe(fleet, i, target, network, occupied):
            start_lane_change(fleet, i, target, network, length)


def _blocked_ahead(sim: SimState, i: int, lane: int, still: np.ndarray) -> bool:
    """A vehicle that will not move stands on `lane` ahead of vehicle i. Changing into such a
    lane ends behind it: at standstill a lane change does not end, and a car stuck halfway
    held up the lane it came from for the rest of the log (builder 12)."""
    fleet, network = sim.fleet, sim.network
    s_i = station_on(network, float(fleet.s[i]), int(fleet.seg[i]), lane)
    ahead = still & (fleet.seg == lane) & (fleet.s > s_i) & ~fleet.parked
    return bool(ahead.any())


# --------------------------------------------------------------------------- director
PLACE = {
    "jaywalker": lambda sim, occ: place_jaywalker(sim),
    "blocked_lane": place_blockage,
    "carpark_exit": lambda sim, occ: place_parked_exit(sim),
}
TRIGGER = {"cut_in": try_cut_in, "lead_brake": try_lead_brake}


def _arm(sim: SimState) -> None:
    if sim.t == 0.0:  # a slow car next to or ahead of the ego from the start (unlogged warm-up)
        rates = np.array([sim.rates.cut_in, sim.rates.lead_brake])
        if rates.sum() > 0 and sim.rng.random() < START_SHARE:
            sim.armed[str(sim.rng.choice(["cut_in", "lead_brake"], p=rates / rates.sum()))] = 0.0
        for kind in PLACE:
            if sim.rng.random() < getattr(sim.rates, kind) * START_MINUTES:
                sim.armed[kind] = 0.0
    for kind in KINDS:
        rate = getattr(sim.rates, kind)
        if kind in sim.armed or sim.t < sim.next_arm.get(kind, 0.0):
            continue
        if sim.rng.random() < rate * DT / 60.0:
            sim.armed[kind] = sim.t


def _done(sim: SimState, kind: str, outcome: str) -> None:
    sim.count(f"{kind}:{outcome}")
    sim.armed.pop(kind, None)
    sim.next_arm[kind] = sim.t + COOLDOWN
    _release_helper(sim, kind)


def _release_helper(sim: SimState, kind: str) -> None:
    helper = sim.helper.pop(kind, -1)
    if helper >= 0:
        sim.fleet.v0_scale[helper] = 1.0


def _helper_in_play(sim: SimState, poses: np.ndarray, kind: str) -> bool:
    """The slow car placed for `kind` can still serve it: not behind the ego, within
    HELPER_REACH m of it, and, for a cut-in, not in the ego's lane (judged off junctions, where
    headings turn). One that drove off while the ego waited at a red, or that the ego passed,
    kept the scenario from placing another until it timed out, mostly after the log's end (17
    of 31 cut-ins on a 40-log world, builder 12)."""
    helper, fleet = sim.helper[kind], sim.fleet
    if helper >= len(poses) or sim.network.segments[int(fleet.seg[0])].is_connector:
        return True  # placed this step / the ego is turning
    if kind == "cut_in" and int(fleet.seg[helper]) == int(fleet.seg[0]):
        return False
    x, y = global_to_local(poses[helper : helper + 1, :2], poses[0])[0]
    return x > -10.0 and float(np.hypot(x, y)) < HELPER_REACH


def direct_scenarios(sim: SimState, poses: np.ndarray, occupied: dict) -> None:
    """Move jaywalkers and parked cars, then arm, place and trigger scenarios for this step
    (vehicles added now get poses from the next step on)."""
    step_jaywalkers(sim, poses)
    release_exits(sim, poses, occupied)
    _arm(sim)
    for kind in list(sim.armed):
        if kind in PLACE:
            if PLACE[kind](sim, occupied):
                _done(sim, kind, "placed")
            continue
        if sim.t >= sim.active_from and TRIGGER[kind](sim, occupied):
            _done(sim, kind, "done")
        elif sim.t - max(sim.armed[kind], sim.active_from) > ARM_TIMEOUT:
            _done(sim, kind, "timeout")
        elif kind in sim.helper and not _helper_in_play(sim, poses, kind):
            _release_helper(sim, kind)
            sim.count(f"{kind}:let_go")
        elif kind not in sim.helper:
            helper = place_slow_car(sim, occupied, neighbour=kind == "cut_in")
            if helper >= 0:
                sim.helper[kind] = helper
                sim.count(f"{kind}:slow_car")
    serve_left_turn(sim, occupied)
