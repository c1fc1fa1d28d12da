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
from flowdrive_pipeline.synth.traffic.scenarios.state import ScenarioRates, SimState
from flowdrive_pipeline.synth.traffic.snapshot import Snapshot, snapshot
from flowdrive_pipeline.synth.traffic.spawn import WorldParams, spawn_fleet

STEPS_PER_FRAME = 5  # 10 Hz simulation, 2 Hz log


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
