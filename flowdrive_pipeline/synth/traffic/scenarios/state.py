"""What every scenario shares: the rates, the director's state over the world, and where and how
things are placed (on the ego's path, out of the sensors' reach, with room to stop)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flowdrive_pipeline.synth.map.roads import LANE_WIDTH, PARKING_WIDTH, RoadNetwork
from flowdrive_pipeline.synth.map.signals import SignalPlan
from flowdrive_pipeline.synth.traffic.agents import Pedestrians, StaticObjects
from flowdrive_pipeline.synth.traffic.expert import Expert
from flowdrive_pipeline.synth.traffic.fleet import Fleet, path_chain, station_on

SPAWN_CLEAR = 85.0  # m from the ego: beyond the rendered (80 m) and annotated (60 m) radius
SPAWN_ALONG = (88.0, 130.0)  # m along the ego's planned path where things are placed
START_ALONG = (65.0, 170.0)  # ... at the start (before the unlogged warm-up: nothing to see yet)

STRIP_OFFSET = LANE_WIDTH / 2 + PARKING_WIDTH / 2  # outer lane centre -> parking strip centre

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
    red_start: float = 0.25  # logs whose ego meets its first light on red (spawn.ego_start)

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


def stop_distance(v: float, decel: float, reaction: float) -> float:
    return v * v / (2.0 * decel) + v * reaction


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


def car_dims(rng: np.random.Generator) -> tuple[float, float, float]:
    return CAR_DIMENSIONS[int(rng.integers(len(CAR_DIMENSIONS)))]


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


def free_to_manoeuvre(fleet: Fleet, j: int) -> bool:
    return bool(
        j != 0
        and fleet.kind[j] == 0
        and not fleet.parked[j]
        and not fleet.blocker[j]
        and fleet.lat0[j] == 0.0
        and fleet.committed[j] < 0
    )


def strip_free(sim: SimState, xy: np.ndarray, clear: float) -> bool:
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


def ego_along(sim: SimState, lane: int, s: float) -> float | None:
    """Distance along the ego's planned path from its reference point to station s of `lane`
    (or the same place on a parallel lane of its roadblock); None when off its path."""
    network = sim.network
    group = network.segments[lane].group
    for fid, start in path_chain(sim.fleet, 0, network):
        if network.segments[fid].group == group:
            return start + station_on(network, s, lane, fid)
    return None
