"""navsim's reactive traffic: vehicles on IDM rails that react to the simulated ego.

    boxes = reactive_agent_boxes(cache, map_api, ego_states)   # (41, N, 5), replaces log replay

navsim v2.2 `traffic_agents_policy: reactive` = `NavsimIDMTrafficAgents` over
`NavsimIDMAgents` (config navsim_IDM_traffic_agents.yaml), which is nuPlan's IDM agents
(`planning/simulation/observation/idm/`: idm_agents_builder.py, idm_agent.py,
idm_agent_manager.py, idm_policy.py) with navsim's builder and manager. What is kept:

- Only VEHICLEs present at t = 0 are simulated; every other track is replayed from the log
  (abstract_traffic_agents_policy.py::simulate_environment), step 0 is the log's.
- Builder: a vehicle is put on the lane (centre in a LANE polygon) or, inside an intersection,
  the lane connector whose baseline heading is closest to its own; snapped onto the baseline
  unless more than `snap_threshold` m off it; dropped if the snapped box meets the ego or a
  vehicle placed before it. Its speed is |v|, its target the lane's speed limit, else 10 m/s.
- Its path is that one baseline, less its last vertex (nuPlan's `create_path_from_se2` drops
  it, `Rail.idm_path`): navsim hands the manager no traffic-light status
  (`getattr(metric_cache, "traffic_light_status", None)` is None), so `plan_route` never
  extends the route and no stop lines are inserted; the end of the path acts as a stopped
  leader (the free-road case: gap = progress to go - length / 2).
- Manager, every 0.1 s step, agent by agent: the nearest occupancy (ego footprint, other
  agents' projected footprints) meeting the path ahead buffered by half the width is the
  leader; its speed along the agent's heading enters IDM (forward Euler, acceleration clipped to
  [-decel_max, accel_max], speed >= 0). Agents farther than `radius` from the ego are dropped.
- Observation: the simulated agents, plus vehicles that were not simulated and are either
  parked off the lanes or farther than `snap_threshold` from their lane (held at their t = 0
  box), when they do not overlap a simulated agent (add_open_loop_parked_vehicles).

The propagation from step t-1 to t uses the ego state at t-1 (navsim builds the ego states from
the simulated array and hands state t-1 to the update of step t).
"""

from __future__ import annotations

import bisect
import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
import shapely

from flowdrive_pipeline.geometry import PACIFICA, normalize_angle
from flowdrive_pipeline.metric_cache.cache import NUM_SIM_STEPS, TRACK_TYPES, MetricCache
from flowdrive_pipeline.metric_cache.route import _baselines
from flowdrive_pipeline.navsim.map_api import (
    INTERSECTIONS,
    LANE_CONNECTOR_POLYGONS,
    LANE_CONNECTORS,
    LANES,
    MapAPI,
)
from flowdrive_pipeline.pdm import geometry_ops as G
from flowdrive_pipeline.pdm.simulation import HEADING, VEL_X, VEL_Y

DT = 0.1  # s, navsim_idm_agents.py update_observation tspan
VEHICLE = TRACK_TYPES.index("vehicle")
STATIONARY_SPEED = 0.1  # m/s, navsim_idm_agents.py get_observation


@dataclass(frozen=True)
class ReactiveParams:
    """navsim planning/script/config/common/traffic_agents_policy/navsim_IDM_traffic_agents.yaml"""

    target_velocity: float = 10.0  # m/s, used when the lane has no speed limit
    min_gap_to_lead_agent: float = 1.0  # m
    headway_time: float = 1.5  # s
    accel_max: float = 1.0  # m/s^2
    decel_max: float = 2.0  # m/s^2
    radius: float = 100.0  # m around the ego
    idm_snap_threshold: float = 3.0  # m
    add_open_loop_parked_vehicles: bool = True


@dataclass
class Rail:
    """A baseline polyline with cumulative stations (nuPlan InterpolatedPath).

    `pose_at` runs ~10^6 times per navhard evaluation, so it works on Python floats (bisect,
    per-segment headings computed once) instead of numpy scalars; the arithmetic is the same."""

    points: np.ndarray  # (P, 2)
    stations: np.ndarray  # (P,)
    speed_limit: float | None
    _stations: list[float] = field(init=False, repr=False)
    _points: list[list[float]] = field(init=False, repr=False)
    _headings: list[float] = field(init=False, repr=False)  # (P - 1,) of each segment
    _idm_path: Rail | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        self._stations = self.stations.tolist()
        self._points = self.points.tolist()
        seg = np.diff(self.points, axis=0)
        self._headings = np.arctan2(seg[:, 1], seg[:, 0]).tolist()

    @classmethod
    def of(cls, points: np.ndarray, speed_limit: float | None) -> Rail:
        steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
        keep = np.concatenate([[True], steps > 1e-9])
        points = points[keep]
        stations = np.concatenate(
            [[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))]
        )
        return cls(points, stations, speed_limit)

    @property
    def length(self) -> float:
        return self._stations[-1]

    def idm_path(self) -> Rail:
        """The path an IDM agent on this baseline follows: the baseline less its last vertex.
        nuPlan idm/utils.py::create_path_from_se2 zips the states with the P - 1 entries of its
        repeated-state mask (`np.diff` of the progress), so the last state never makes it into
        the agent's InterpolatedPath; the path, and the free-road gap to its end, stop one
        vertex (0.5 m on nuPlan baselines) short. Stations are unchanged, so a progress
        measured on the baseline (the builder's) holds on the path."""
        if self._idm_path is None:
            keep = self.points[:-1] if len(self.points) > 2 else self.points
            self._idm_path = Rail.of(keep, self.speed_limit)
        return self._idm_path

    def clamp(self, s: float) -> float:
        return min(max(float(s), 0.0), self.length)

    def pose_at(self, s: float) -> np.ndarray:
        """(3,) x, y, heading at station s (clamped to the path)."""
        return np.array(self.pose_tuple(s))

    def pose_tuple(self, s: float) -> tuple[float, float, float]:
        s = self.clamp(s)
        k = min(max(bisect.bisect_right(self._stations, s) - 1, 0), len(self._points) - 2)
        (x0, y0), (x1, y1) = self._points[k], self._points[k + 1]
        w = (s - self._stations[k]) / max(self._stations[k + 1] - self._stations[k], 1e-12)
        return x0 + w * (x1 - x0), y0 + w * (y1 - y0), self._headings[k]

    def nearest(self, xy: np.ndarray) -> tuple[float, float]:
        """(station, distance) of the path point nearest `xy`."""
        line = shapely.LineString(self.points)
        point = shapely.Point(xy)
        return float(line.project(point)), float(line.distance(point))

    def centreline(self, start: float, end: float) -> shapely.LineString:
        """The path between two stations (clamped; a 1 mm stub when they coincide)."""
        start, end = self.clamp(start), self.clamp(end)
        lo = bisect.bisect_right(self._stations, start)  # first station > start
        hi = bisect.bisect_left(self._stations, end)  # first station >= end
        inner = self.points[lo:max(hi, lo)]
        pts = np.empty((len(inner) + 2, 2))  # (n + 2, 2)
        pts[0], pts[1:-1], pts[-1] = self.pose_tuple(start)[:2], inner, self.pose_tuple(end)[:2]
        if end - start < 1e-6:
            pts = np.array([pts[0], (pts[0, 0] + 1e-3, pts[0, 1])])
        return shapely.linestrings(pts)

    def corridor(self, start: float, end: float, half_width: float) -> shapely.Geometry:
        """The path between two stations buffered by half_width with flat caps."""
        return self.centreline(start, end).buffer(half_width, cap_style="flat")


@dataclass
class MapRails:
    """What the builder needs from the map, built once per map."""

    lanes: np.ndarray  # (L,) lane polygons
    lane_ids: np.ndarray  # (L,)
    connectors: np.ndarray  # (C,) lane-connector polygons
    connector_ids: np.ndarray  # (C,)
    intersections: np.ndarray  # (I,) polygons
    rails: dict[int, Rail]


def _speed_limits(map_api: MapAPI) -> dict[int, float]:
    out: dict[int, float] = {}
    for name in (LANES, LANE_CONNECTORS):
        layer = map_api.layer(name)
        if "speed_limit_mps" not in layer.attributes:
            continue
        for fid, value in zip(layer.fid, layer.column("speed_limit_mps"), strict=True):
            if value is not None and value == value and float(value) > 0.0:
                out[int(fid)] = float(value)
    return out


def map_rails(map_api: MapAPI) -> MapRails:
    def build(api: MapAPI) -> MapRails:
        limits = _speed_limits(api)
        conn = api.layer(LANE_CONNECTOR_POLYGONS)
        conn_ids = conn.id_column("lane_connector_fid") if len(conn) else np.zeros(0, np.int64)
        return MapRails(
            lanes=api.layer(LANES).geometry,
            lane_ids=api.layer(LANES).fid.astype(np.int64),
            connectors=conn.geometry,
            connector_ids=conn_ids,
            intersections=api.layer(INTERSECTIONS).geometry,
            rails={i: Rail.of(p, limits.get(i)) for i, p in _baselines(api).items() if len(p) >= 2},
        )

    return map_api.derived("reactive_traffic.map_rails", build)


def starting_rail(rails: MapRails, pose: np.ndarray) -> tuple[Rail | None, float, float]:
    """nuplan idm_agents_builder.py::get_starting_segment -> (rail, progress, lateral distance):
    lanes holding the centre, else (inside an intersection) connectors holding it; the one whose
    nearest baseline heading is closest to the agent's (wrapped, where nuPlan subtracts raw)."""
    point = shapely.Point(pose[:2])
    ids = rails.lane_ids[shapely.intersects(rails.lanes, point)] if len(rails.lanes) else []
    if len(ids) == 0:
        in_junction = (
            len(rails.intersections) and shapely.intersects(rails.intersections, point).any()
        )
        if not in_junction or not len(rails.connectors):
            return None, 0.0, 0.0
        ids = rails.connector_ids[shapely.intersects(rails.connectors, point)]
    best: tuple[Rail | None, float, float] = (None, 0.0, 0.0)
    best_diff = np.inf
    for i in ids:
        rail = rails.rails.get(int(i))
        if rail is None:
            continue
        s, d = rail.nearest(pose[:2])
        diff = abs(float(normalize_angle(rail.pose_at(s)[2] - pose[2])))
        if diff < best_diff:
            best, best_diff = (rail, s, d), diff
    return best


@dataclass
class IDMAgent:
    """nuplan idm_agent.py: longitudinal state along one rail."""

    track: int  # column in the metric cache's agent arrays
    rail: Rail
    progress: float
    velocity: float
    length: float
    width: float
    target_velocity: float

    _pose: tuple[float, float, float] | None = field(default=None, init=False, repr=False)
    _box: shapely.Geometry | None = field(default=None, init=False, repr=False)
    _at: float = field(default=math.nan, init=False, repr=False)  # progress of _pose / _box

    def pose_tuple(self) -> tuple[float, float, float]:
        """x, y, heading at the current progress (memoised: read several times per step)."""
        if self._at != self.progress:
            self._pose, self._box = self.rail.pose_tuple(self.progress), None
            self._at = self.progress
        return self._pose  # type: ignore[return-value]

    def box(self) -> shapely.Geometry:
        pose = self.pose_tuple()
        if self._box is None:
            corners = G.agent_corners(np.array([[*pose, self.length, self.width]]))[0]  # (4, 2)
            self._box = shapely.Polygon(corners)
        return self._box

    def projected_footprint(self, headway: float) -> shapely.Geometry:
        """idm_agent.py::projected_footprint: the path from the rear to the front plus v x
        headway, buffered by half the width, united with the box."""
        ahead = self.progress + self.length / 2 + self.velocity * headway
        path = self.rail.corridor(self.progress - self.length / 2, ahead, self.width / 2)
        return shapely.union(path, self.box())


def idm_step(agent: IDMAgent, gap: float, lead_velocity: float, length_rear: float,
             p: ReactiveParams) -> None:  # fmt: skip
    """nuplan idm_policy.py idm_model + solve_forward_euler_idm_policy, from progress 0."""
    v = agent.velocity
    s_star = (
        p.min_gap_to_lead_agent
        + v * p.headway_time
        + v * (v - lead_velocity) / (2.0 * np.sqrt(p.accel_max * p.decel_max))
    )
    s_alpha = max(gap - length_rear, p.min_gap_to_lead_agent)
    accel = p.accel_max * (1.0 - (v / agent.target_velocity) ** 4 - (s_star / s_alpha) ** 2)
    agent.progress += DT * v
    agent.velocity = max(v + DT * float(np.clip(accel, -p.decel_max, p.accel_max)), 0.0)


def ego_polygon(state: np.ndarray) -> shapely.Geometry:
    return shapely.Polygon(G.ego_coords(state[None, None])[0, 0, :4])


def ego_center(state: np.ndarray) -> np.ndarray:
    h = state[HEADING]
    return state[:2] + PACIFICA.rear_axle_to_center * np.array([np.cos(h), np.sin(h)])


@dataclass
class Unsimulated:
    """A t = 0 vehicle left off the rails that may still be observed, held at its t = 0 box."""

    track: int
    box: shapely.Geometry
    eligible: bool  # parked off the lanes, or farther than the snap threshold from its lane


def current_vehicles(cache: MetricCache) -> np.ndarray:
    """Columns of the vehicles present at t = 0 (the policy's simulated tracks)."""
    return np.flatnonzero((cache.agent_types == VEHICLE) & ~np.isnan(cache.agent_boxes[0, :, 0]))


def build_agents(
    cache: MetricCache, rails: MapRails, ego_state: np.ndarray, p: ReactiveParams
) -> tuple[list[IDMAgent], list[Unsimulated]]:
    """navsim navsim_idm_agents_builder.py::build_idm_agents_on_map_rails (+ the candidates
    for navsim_idm_agents.py's open-loop parked vehicles)."""
    placed = [ego_polygon(ego_state)]
    agents: list[IDMAgent] = []
    left: list[Unsimulated] = []
    for j in current_vehicles(cache):
        x, y, heading, length, width = cache.agent_boxes[0, j]
        pose = np.array([x, y, heading])
        box = shapely.Polygon(G.agent_corners(cache.agent_boxes[0, j][None])[0])
        rail, progress, lateral = starting_rail(rails, pose)
        if rail is None or lateral > p.idm_snap_threshold:
            left.append(
                Unsimulated(int(j), box, _open_loop_eligible(cache, j, rails, rail, lateral, p))
            )
            continue
        speed, limit = float(cache.agent_speed[j]), rail.speed_limit or p.target_velocity
        agent = IDMAgent(int(j), rail.idm_path(), progress, speed, float(length), float(width),
                         limit)  # fmt: skip
        snapped = agent.box()
        if any(snapped.intersects(g) for g in placed):
            left.append(Unsimulated(int(j), box, False))  # in lane, within snap: case 1/2 fail
            continue
        placed.append(snapped)
        agents.append(agent)
    return agents, left


def _open_loop_eligible(
    cache: MetricCache, j: int, rails: MapRails, rail: Rail | None, lateral: float,
    p: ReactiveParams,
) -> bool:  # fmt: skip
    """navsim_idm_agents.py get_observation: stationary and in no lane / intersection (case 1),
    or farther than the snap threshold from its starting segment (case 2)."""
    point = shapely.Point(cache.agent_boxes[0, j, :2])
    in_lanes = bool(len(rails.lanes) and shapely.intersects(rails.lanes, point).any()) or bool(
        len(rails.intersections) and shapely.intersects(rails.intersections, point).any()
    )
    stationary = cache.agent_speed[j] < STATIONARY_SPEED
    return (stationary and not in_lanes) or (rail is not None and lateral > p.idm_snap_threshold)


def _leader(
    agent: IDMAgent, own: shapely.Geometry, occupancy: dict[object, shapely.Geometry],
    ego_state: np.ndarray, by_track: dict[int, IDMAgent], p: ReactiveParams,
) -> tuple[float, float, float]:  # fmt: skip
    """(gap, lead speed along the agent's heading, length_rear) as idm_agent_manager.py."""
    keys = [k for k in occupancy if k != agent.track]
    geoms = np.array([occupancy[k] for k in keys], dtype=object)
    half_width = agent.width / 2
    hit: np.ndarray = np.zeros(0, np.int64)
    if len(geoms):
        ahead = agent.rail.centreline(agent.progress, agent.rail.length)
        # the flat-capped corridor lies within half_width of its centreline, so only what is
        # that near can meet it; buffering (the costly part) is skipped when nothing is
        near = np.flatnonzero(shapely.dwithin(geoms, ahead, half_width + 1e-6))
        if len(near):
            corridor = ahead.buffer(half_width, cap_style="flat")
            hit = near[shapely.intersects(geoms[near], corridor)]
    if len(hit) == 0:  # free road: the end of the path stops the agent
        return agent.rail.length - agent.progress, 0.0, agent.length / 2
    distances = shapely.distance(own, geoms[hit])
    nearest = keys[int(hit[int(np.argmin(distances))])]
    heading = agent.pose_tuple()[2]
    if nearest == "ego":
        speed = float(np.hypot(ego_state[VEL_X], ego_state[VEL_Y]))
        relative = ego_state[HEADING] - heading
    else:
        lead = by_track[int(nearest)]
        speed, relative = lead.velocity, lead.pose_tuple()[2] - heading
    return float(np.min(distances)), speed * float(np.cos(normalize_angle(relative))), 0.0


def _distance(pose: tuple[float, float, float], xy: np.ndarray) -> float:
    dx, dy = pose[0] - float(xy[0]), pose[1] - float(xy[1])
    return math.sqrt(dx * dx + dy * dy)  # as np.linalg.norm, in Python floats


def propagate(
    agents: list[IDMAgent], occupancy: dict[object, shapely.Geometry], ego_state: np.ndarray,
    p: ReactiveParams,
) -> list[IDMAgent]:  # fmt: skip
    """One 0.1 s step of idm_agent_manager.py::propagate_agents; returns the agents in range."""
    occupancy["ego"] = ego_polygon(ego_state)
    center = ego_center(ego_state)
    keep = [a for a in agents if _distance(a.pose_tuple(), center) <= p.radius]
    for gone in set(a.track for a in agents) - set(a.track for a in keep):
        occupancy.pop(gone, None)
    by_track = {a.track: a for a in keep}
    for agent in keep:
        gap, lead_speed, length_rear = _leader(
            agent, occupancy[agent.track], occupancy, ego_state, by_track, p
        )
        idm_step(agent, gap, lead_speed, length_rear, p)
        occupancy[agent.track] = agent.projected_footprint(p.headway_time)
    return keep


def reactive_agent_boxes(
    cache: MetricCache,
    map_api: MapAPI,
    ego_states: np.ndarray,
    p: ReactiveParams = ReactiveParams(),
) -> np.ndarray:
    """(41, N, 5) agent boxes with the t = 0 vehicles simulated against `ego_states` (41, 11);
    every other track as in the log."""
    rails = map_rails(map_api)
    agents, left = build_agents(cache, rails, ego_states[0], p)
    boxes = cache.agent_boxes.copy()
    # only t = 0 vehicles are the policy's tracks: the rest of the vehicles' steps are emptied
    # (the pose; sizes stay, ScenePrep takes them from any step)
    boxes[1:, cache.agent_types == VEHICLE, :3] = np.nan
    occupancy: dict[object, shapely.Geometry] = {a.track: a.box() for a in agents}
    for step in range(1, NUM_SIM_STEPS):
        agents = propagate(agents, occupancy, ego_states[step - 1], p)
        active = [a.box() for a in agents]
        for a in agents:
            boxes[step, a.track] = [*a.pose_tuple(), a.length, a.width]
        if p.add_open_loop_parked_vehicles:
            for u in left:
                if u.eligible and not any(u.box.intersects(g) for g in active):
                    boxes[step, u.track] = cache.agent_boxes[0, u.track]
    return boxes


def reactive_cache(cache: MetricCache, map_api: MapAPI, ego_states: np.ndarray) -> MetricCache:
    """A copy of `cache` whose agents react to `ego_states` (for ScenePrep.from_cache)."""
    return dataclasses.replace(cache, agent_boxes=reactive_agent_boxes(cache, map_api, ego_states))
