"""One log's world simulated at 10 Hz: signals, pedestrians, traffic and the expert ego.

    record = simulate_log(network, rng, num_frames=40)

The record keeps the ego at 10 Hz (for comfort checks) and a snapshot of every agent and light
at each 2 Hz log frame, after `warmup_s` of unlogged driving so the traffic has settled.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np

from flowdrive_pipeline.synth.map.roads import RoadNetwork
from flowdrive_pipeline.synth.map.signals import SignalPlan, signal_plans
from flowdrive_pipeline.synth.traffic import expert as ex
from flowdrive_pipeline.synth.traffic.agents import (
    PEDESTRIAN_SIZE,
    STATIC_SIZES,
    WALKER,
    Pedestrians,
    StaticObjects,
    place_static_objects,
    spawn_pedestrians,
    step_pedestrians,
)
from flowdrive_pipeline.synth.traffic.fleet import (
    DT,
    FAR,
    OLD_LANE_RELEASE,
    Fleet,
    SegmentTable,
    advance,
    extend_plan,
    immovable,
    lateral_offsets,
    occupancy,
    path_chain,
    quintic_progress,
    update_lateral,
)
from flowdrive_pipeline.synth.traffic.following import (
    HANG_BACK,
    TRAFFIC_DRIVER,
    desired_speed,
    following_acceleration,
    leader_gaps,
    pedestrian_gap,
)
from flowdrive_pipeline.synth.traffic.junctions import (
    next_junction,
    release_commitments,
    signal_gap,
)
from flowdrive_pipeline.synth.traffic.scenarios.director import direct_scenarios
from flowdrive_pipeline.synth.traffic.scenarios.jaywalkers import (
    anticipated_jaywalkers,
    on_road_pedestrians,
)
from flowdrive_pipeline.synth.traffic.scenarios.lane_changes import traffic_lane_changes
from flowdrive_pipeline.synth.traffic.scenarios.obstacles import blocked_lanes
from flowdrive_pipeline.synth.traffic.scenarios.state import CAR_DIMENSIONS, ScenarioRates, SimState

STEPS_PER_FRAME = 5  # 10 Hz simulation, 2 Hz log


@dataclass(frozen=True)
class WorldParams:
    warmup_s: float = 6.0
    tail_s: float = 6.0  # simulated after the last frame, for the route
    vehicles_per_lane_km: float = 7.0
    walkers: int = 14
    crossers: int = 10
    parked: int = 14
    static_objects: int = 8


@dataclass
class Snapshot:
    """Agents and lights at one 2 Hz frame (global frame)."""

    boxes: np.ndarray  # (N, 7) x, y, z, l, w, h, yaw
    names: list[str]
    velocities: np.ndarray  # (N, 2)
    track_ids: list[int]  # stable per agent
    lights: list[tuple[int, bool]]
    # (junction, approach arm) -> "green" / "yellow" / "red": what the signal heads show
    signal_states: dict[tuple[int, int], str] = field(default_factory=dict)


@dataclass
class SimRecord:
    ego_pose: np.ndarray  # (T, 3) rear axle, 10 Hz, from the first logged step to the tail end
    ego_speed: np.ndarray  # (T,)
    ego_accel: np.ndarray  # (T,) longitudinal
    ego_group: np.ndarray  # (T,) roadblock / roadblock connector the ego is on
    ego_chain: list[list[tuple[int, float]]]  # per frame: planned (segment, start) chain
    snapshots: list[Snapshot] = field(default_factory=list)
    lane_changes: int = 0
    final_plan_groups: list[int] = field(default_factory=list)  # the ego's plan at the end
    scenario_events: dict[str, int] = field(default_factory=dict)  # set up, by kind:outcome
    timeline: list[tuple[float, str]] = field(default_factory=list)  # (sim time s, event)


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


def fleet_poses(fleet: Fleet, table: SegmentTable) -> np.ndarray:
    """(N, 3) reference poses (traffic: box centre, ego: rear axle), lateral offsets applied."""
    poses = table.poses(fleet.seg, fleet.s)
    d, slope = lateral_offsets(fleet)
    h = poses[:, 2].copy()
    poses[:, 0] -= d * np.sin(h)
    poses[:, 1] += d * np.cos(h)
    poses[:, 2] = h + np.arctan(slope)
    return poses


def old_lane_gaps(
    fleet: Fleet, occupied: dict, gaps: np.ndarray, lead_v: np.ndarray, lead: np.ndarray
) -> None:
    """A lane changer keeps the leader of the lane it leaves in view while it would still
    overlap it on reaching it (predicted share of the lateral move < OLD_LANE_RELEASE)."""
    for i in np.flatnonzero(fleet.old_lane >= 0):
        old = [(int(fleet.old_lane[i]), -float(fleet.s[i]))]  # stations map ~1:1 on parallel lanes
        chains = [old if j == i else [] for j in range(len(fleet))]
        g, v, j = leader_gaps(fleet, chains, occupied, only=int(i))
        if g[i] >= gaps[i] or j[i] < 0:
            continue
        q, _ = quintic_progress((fleet.lat_travel[i] + g[i]) / fleet.lat_length[i])
        if q < OLD_LANE_RELEASE:
            gaps[i], lead_v[i], lead[i] = g[i], v[i], j[i]


def accelerations(
    fleet: Fleet,
    network: RoadNetwork,
    plans: list[SignalPlan],
    peds_xy: np.ndarray,
    t: float,
    v0_cache: np.ndarray,
    step: int,
    poses: np.ndarray,
    occupied: dict,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Accelerations of every vehicle (`following.following_acceleration`; traffic refreshes its
    desired speed every 5th step), with each vehicle's leader gap and index."""
    chains = [path_chain(fleet, i, network) for i in range(len(fleet))]
    gaps, lead_v, lead = leader_gaps(fleet, chains, occupied)
    old_lane_gaps(fleet, occupied, gaps, lead_v, lead)
    still = immovable(fleet, t)
    acc = np.zeros(len(fleet))
    near_peds = np.linalg.norm(poses[:, None, :2] - peds_xy[None], axis=-1) < 45.0  # (N, P)
    for i, chain in enumerate(chains):
        p = ex.EGO_DRIVER if i == 0 else TRAFFIC_DRIVER
        if fleet.parked[i] or fleet.blocker[i] or fleet.hold_until[i] > t:
            acc[i] = -p.b_max  # standing (clamped at zero speed below)
            continue
        gap = gaps[i] - (HANG_BACK if lead[i] >= 0 and still[lead[i]] else 0.0)
        view = next_junction(fleet, i, chain, network, p)
        stop = signal_gap(
            fleet, i, view, gaps[i] + fleet.front[i], plans, t, p, network, float(lead_v[i])
        )
        ped = pedestrian_gap(
            chain, network, peds_xy[near_peds[i]], fleet.width[i] / 2, fleet.front[i]
        )
        if i == 0 or (step + i) % 5 == 0 or np.isnan(v0_cache[i]):
            v0_cache[i] = desired_speed(chain, network, p) * fleet.v0_scale[i]
        v0 = v0_cache[i]
        a = following_acceleration(fleet, i, v0, gap, float(lead_v[i]), min(stop, ped), p)
        b_max = p.b_max
        if fleet.brake_until[i] > t:  # a scripted hard stop (scenarios/leaders.py lead_brake)
            b_max = max(b_max, float(fleet.brake[i]))
            a = min(a, -float(fleet.brake[i]))
        acc[i] = max(a, -b_max)
    return acc, gaps, lead


PEDESTRIAN_TRACKS = 100_001  # track ids: vehicles 1.., pedestrians, statics, cones of zones
STATIC_TRACKS = 200_001
CONE_TRACKS = 300_001


def cone_zone_boxes(pose: np.ndarray, length: float, width: float) -> np.ndarray:
    """(11, 7) a lane closure: a barrier across its upstream end, cones along both edges."""
    h = pose[2]
    along, across = np.array([np.cos(h), np.sin(h)]), np.array([-np.sin(h), np.cos(h)])
    rows = []
    for x in np.linspace(-length / 2 + 1.0, length / 2, 5):
        for y in (-width / 2 + 0.2, width / 2 - 0.2):
            xy = pose[:2] + x * along + y * across
            rows.append(
                [*xy, STATIC_SIZES["traffic_cone"][2] / 2, *STATIC_SIZES["traffic_cone"], h]
            )
    xy = pose[:2] - (length / 2 - 0.3) * along
    rows.append([*xy, STATIC_SIZES["barrier"][2] / 2, *STATIC_SIZES["barrier"], h])
    return np.array(rows)


def snapshot(
    fleet: Fleet,
    poses: np.ndarray,
    peds: Pedestrians,
    statics: StaticObjects,
    network: RoadNetwork,
    plans: list[SignalPlan],
    t: float,
) -> Snapshot:
    cars = np.flatnonzero(fleet.kind == 0)[1:]  # the ego (0) is no agent
    veh = np.column_stack(
        [
            poses[cars, :2],
            fleet.height[cars] / 2,
            fleet.length[cars],
            fleet.width[cars],
            fleet.height[cars],
            poses[cars, 2],
        ]
    )
    veh_vel = fleet.v[cars, None] * np.stack([np.cos(poses[cars, 2]), np.sin(poses[cars, 2])], -1)
    pp = peds.poses()
    ped = np.column_stack(
        [
            pp[:, :2],
            np.full(len(pp), PEDESTRIAN_SIZE[2] / 2),
            np.tile(PEDESTRIAN_SIZE, (len(pp), 1)),
            pp[:, 2],
        ]
    )
    zones = [
        cone_zone_boxes(poses[i], fleet.length[i], fleet.width[i])
        for i in np.flatnonzero(fleet.kind == 1)
    ]
    zone_boxes = np.concatenate(zones) if zones else np.zeros((0, 7))
    zone_names = [("traffic_cone" if b[3] < 0.5 else "barrier") for b in zone_boxes]
    zone_ids = [CONE_TRACKS + 16 * i + m for i, z in enumerate(zones) for m in range(len(z))]
    boxes = np.concatenate([veh, ped.reshape(-1, 7), statics.boxes, zone_boxes])
    velocities = np.concatenate(
        [
            veh_vel,
            peds.velocities().reshape(-1, 2),
            np.zeros((len(statics.boxes) + len(zone_boxes), 2)),
        ]
    )
    names = ["vehicle"] * len(cars) + ["pedestrian"] * len(pp) + list(statics.names) + zone_names
    track_ids = (
        [int(i) for i in cars]
        + [PEDESTRIAN_TRACKS + k for k in range(len(pp))]
        + [STATIC_TRACKS + k for k in range(len(statics.boxes))]
        + zone_ids
    )
    lights = [(c.fid, plans[c.junction].is_red(c.arm, t)) for c in network.connectors]
    states = {(j.index, arm): plans[j.index].state(arm, t) for j in network.junctions
              for arm in j.incoming}
    return Snapshot(boxes, names, velocities, track_ids, lights, states)


@dataclass
class WorldState:
    """Everything the 10 Hz loop changes. `fork_world` deep-copies it, so a follow-up scene
    (synth/followups.py) can branch off the logged drive at any step."""

    plans: list[SignalPlan]
    fleet: Fleet
    peds: Pedestrians
    statics: StaticObjects
    expert: ex.Expert
    table: SegmentTable  # read-only, shared by forks
    v0_cache: np.ndarray
    rng: np.random.Generator
    scenarios: SimState  # scenario director (shares fleet, pedestrians, expert, plans)


def start_world(
    network: RoadNetwork,
    rng: np.random.Generator,
    params: WorldParams = WorldParams(),
    rates: ScenarioRates = ScenarioRates(),
) -> WorldState:
    plans = signal_plans([j.arms for j in network.junctions], rng)
    red_start = bool(rng.random() < rates.red_start)
    fleet = spawn_fleet(network, params, rng, plans, red_start)
    peds = spawn_pedestrians(network, params.walkers, params.crossers, rng)
    statics = place_static_objects(network, params.parked, params.static_objects, rng)
    expert = ex.Expert(rng, left_weight=rates.left_weight)
    fleet.stop_onset[0] = rng.uniform(*ex.STOP_ONSET)
    scenarios = SimState(
        network,
        fleet,
        peds,
        statics,
        expert,
        plans,
        rates,
        np.random.default_rng(rng.integers(2**63)),
    )
    # cut-ins and hard braking after the first scene's current frame (1.5 s into the log)
    scenarios.active_from = params.warmup_s + 2.0
    scenarios.red_start = red_start
    return WorldState(
        plans,
        fleet,
        peds,
        statics,
        expert,
        SegmentTable(network),
        np.full(len(fleet), np.nan),
        rng,
        scenarios,
    )


def fork_world(world: WorldState, network: RoadNetwork) -> WorldState:
    """An independent copy (rng state included); the map and the segment table are shared."""
    return copy.deepcopy(world, memo={id(network): network, id(world.table): world.table})


def plan_step(world: WorldState, network: RoadNetwork, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Scenarios, route choice, lane changes and IDM at step k -> (N, 3) poses and (N,)
    accelerations (vehicles a scenario adds now are included)."""
    fleet, expert, rng, sim = world.fleet, world.expert, world.rng, world.scenarios
    t = k * DT
    sim.t = t
    blocked = blocked_lanes(sim)
    ex.on_new_lane(expert, fleet, network, blocked)
    ex.avoid_blockage(expert, fleet, network, blocked)
    for i in range(len(fleet)):
        extend_plan(fleet, i, network, rng)
    poses, occupied = fleet_poses(fleet, world.table), occupancy(fleet, network)
    before = _fleet_layout(fleet)
    direct_scenarios(sim, poses, occupied)
    world.statics = sim.statics
    if _fleet_layout(fleet) != before:  # vehicles added, a lane change or pull-out started
        for i in range(before[0], len(fleet)):
            extend_plan(fleet, i, network, rng)
        grown = np.full(len(fleet) - len(world.v0_cache), np.nan)
        world.v0_cache = np.concatenate([world.v0_cache, grown])
        poses, occupied = fleet_poses(fleet, world.table), occupancy(fleet, network)
    peds = world.peds
    walking = peds.poses()[on_road_pedestrians(peds) & (peds.crosswalk != WALKER), :2]
    # and where walking jaywalkers will be: drivers brake for one stepping into the road
    walking = np.concatenate([walking, anticipated_jaywalkers(peds)])
    acc, gaps, lead = accelerations(
        fleet, network, world.plans, walking, t, world.v0_cache, k, poses, occupied
    )
    blockage = gaps[0] if lead[0] >= 0 and immovable(fleet, t)[lead[0]] else FAR
    # not while a hard-braking leader is being set up (its leader is the car to brake). A cut-in
    # being set up no longer stops it: armed most of the time, that suppressed most overtakes
    # (builder 8), and passing slow cars is how the ego meets the neighbouring lane's traffic
    # (completed cut-ins 7 -> 15 on a 40-log world)
    if lead[0] >= 0 and blockage >= FAR and "lead_brake" not in sim.armed:
        leader = (float(gaps[0]), float(fleet.v[lead[0]]))
        ex.consider_overtaking(
            expert, fleet, network, occupied, leader, world.v0_cache[0], blocked_lanes(sim)
        )
    ex.try_lane_change(expert, fleet, network, occupied, blockage)
    traffic_lane_changes(sim, occupied, gaps, lead)
    acc[0] = ex.smooth_acceleration(expert, acc[0], DT)
    acc = np.maximum(acc, -fleet.v / DT)  # a vehicle stops, it does not reverse
    return poses, acc


def _fleet_layout(fleet: Fleet) -> tuple[int, int, int, float]:
    """What poses and lane occupancy depend on, besides motion (which the director leaves)."""
    return len(fleet), int(fleet.seg.sum()), int(fleet.parked.sum()), float(fleet.lat0.sum())


def finish_step(
    world: WorldState, network: RoadNetwork, k: int, poses: np.ndarray, acc: np.ndarray
) -> None:
    """Integrate vehicles and pedestrians over one step."""
    fleet, expert = world.fleet, world.expert
    fleet.a = acc
    advance(fleet, network)
    if fleet.v[0] == 0.0:
        expert.a_prev = max(expert.a_prev, 0.0)
    update_lateral(fleet)
    release_commitments(fleet, network)
    step_pedestrians(world.peds, world.plans, k * DT, DT, poses[:, :2], world.rng)


def advance_world(world: WorldState, network: RoadNetwork, k_from: int, k_to: int) -> None:
    """Unrecorded steps k_from .. k_to - 1."""
    for k in range(k_from, k_to):
        poses, acc = plan_step(world, network, k)
        finish_step(world, network, k, poses, acc)


def record_world(
    world: WorldState, network: RoadNetwork, k_from: int, num_frames: int, tail_s: float
) -> SimRecord:
    """Steps from k_from on, recorded: 2 Hz snapshots of `num_frames` frames, then `tail_s` of
    unlogged driving for the route."""
    fleet = world.fleet
    logged = (num_frames - 1) * STEPS_PER_FRAME + 1
    steps = logged + int(round(tail_s / DT))
    rec = SimRecord(
        np.zeros((steps, 3)),
        np.zeros(steps),
        np.zeros(steps),
        np.zeros(steps, dtype=np.int64),
        [],
        [],
    )
    for r in range(steps):
        k = k_from + r
        poses, acc = plan_step(world, network, k)
        rec.ego_pose[r], rec.ego_speed[r], rec.ego_accel[r] = poses[0], fleet.v[0], acc[0]
        rec.ego_group[r] = network.segments[int(fleet.seg[0])].group
        if r < logged and r % STEPS_PER_FRAME == 0:
            rec.ego_chain.append(path_chain(fleet, 0, network))
            rec.snapshots.append(
                snapshot(fleet, poses, world.peds, world.statics, network, world.plans, k * DT)
            )
        finish_step(world, network, k, poses, acc)
    rec.lane_changes = world.expert.lane_changes
    rec.scenario_events = dict(world.scenarios.events)
    rec.timeline = list(world.scenarios.timeline)
    extend_plan(fleet, 0, network, world.rng, lookahead=250.0)  # the route goes on past the log
    rec.final_plan_groups = [network.segments[f].group for f in [int(fleet.seg[0]), *fleet.plan[0]]]
    return rec


def simulate_log(
    network: RoadNetwork,
    rng: np.random.Generator,
    num_frames: int,
    params: WorldParams = WorldParams(),
    rates: ScenarioRates = ScenarioRates(),
) -> SimRecord:
    world = start_world(network, rng, params, rates)
    warm = int(round(params.warmup_s / DT))
    advance_world(world, network, 0, warm)
    return record_world(world, network, warm, num_frames, params.tail_s)
