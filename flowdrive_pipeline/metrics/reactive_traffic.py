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

Speed, without changing a bit (benchmarks/reactive_traffic.py checks the boxes against the plain
revision): a projected footprint is built only when a leader search's bounding-box test cannot
rule it out (`Occupant`); footprints, corridors and the predicates between them go through a
per-map `GeometryMemo`, since the scenes of a navhard group share their vehicles' states; box
corners are computed in Python floats with numpy's own cos / sin of each rail segment.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
from collections import OrderedDict
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from typing import Any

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


Bounds = tuple[float, float, float, float]  # xmin, ymin, xmax, ymax
# m: slack on top of every bounding-box test, far above the rounding of the coordinates that
# build the boxes (ulps of ~10^3 m), so the tests only exclude what the exact one would too
BOUNDS_SLACK = 1e-3


def apart(a: Bounds, b: Bounds, reach: float) -> bool:
    """Boxes a and b more than `reach` (+ slack) apart along x or y: then no point of a shape in
    a is within `reach` of a shape in b, and dwithin / intersects between them is False."""
    gap = reach + BOUNDS_SLACK
    return a[0] - b[2] > gap or b[0] - a[2] > gap or a[1] - b[3] > gap or b[1] - a[3] > gap


def widened(b: Bounds, by: float) -> Bounds:
    return b[0] - by, b[1] - by, b[2] + by, b[3] + by


def hull(a: Bounds, b: Bounds) -> Bounds:
    return min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3])


class Occupant:
    """A shape in the manager's occupancy map, with a box holding it. The geometry is built the
    first time a test needs it: most projected footprints are never near anything's path, and
    building them (a buffer and a union) is most of the manager's cost. `key`, when not None,
    determines the geometry (GeometryMemo), so relations to it can be memoised too."""

    __slots__ = ("bounds", "key", "_build", "_geometry")

    def __init__(
        self, bounds: Bounds, build: Callable[[], shapely.Geometry], key: Hashable | None = None
    ) -> None:
        self.bounds, self.key = bounds, key
        self._build: Callable[[], shapely.Geometry] | None = build
        self._geometry: shapely.Geometry | None = None

    @classmethod
    def of(cls, geometry: shapely.Geometry, bounds: Bounds | None = None) -> Occupant:
        """An occupant built already (`bounds`: shapely.bounds(geometry) if known)."""
        if bounds is None:
            bounds = tuple(shapely.bounds(geometry).tolist())  # type: ignore[assignment]
        occupant = cls(bounds, lambda: geometry)  # type: ignore[arg-type]
        occupant._geometry, occupant._build = geometry, None
        return occupant

    def geometry(self) -> shapely.Geometry:
        if self._geometry is None:
            self._geometry = self._build()  # type: ignore[misc]
            self._build = None  # drop what the closure holds
        return self._geometry


class _LeastRecentlyUsed:
    """A dict of at most `capacity` entries that forgets the least recently used."""

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self._items: OrderedDict[Hashable, Any] = OrderedDict()

    def get(self, key: Hashable) -> Any:
        value = self._items.get(key)
        if value is not None:
            self._items.move_to_end(key)
        return value

    def put(self, key: Hashable, value: Any) -> None:
        self._items[key] = value
        if len(self._items) > self.capacity:
            self._items.popitem(last=False)

    def clear(self) -> None:
        self._items.clear()


class GeometryMemo:
    """Geometries, and relations between them, keyed by what fully determines them.

    The scenes of a navhard group share their vehicles' t = 0 states (the follow-ups of one
    frame; a stage-1 scene scored for the agent and for the human), so a vehicle the ego does
    not disturb goes through the same states in each: its footprints and corridors need
    building once, and a predicate or distance between two of them computing once: the same
    GEOS operation on the same inputs gives the same result. A group needs 400-5000 geometries
    and fewer relations (navhard of the paper workspace); the bounds keep a long evaluation's
    memory flat."""

    def __init__(self, shapes: int = 8192, relations: int = 16384) -> None:
        self._shapes = _LeastRecentlyUsed(shapes)
        self._relations = _LeastRecentlyUsed(relations)

    def shape(self, key: Hashable, build: Callable[[], shapely.Geometry]) -> shapely.Geometry:
        geometry = self._shapes.get(key)
        if geometry is None:
            geometry = build()
            self._shapes.put(key, geometry)
        return geometry

    def relations(
        self, keys: list[Hashable | None], compute: Callable[[list[int]], np.ndarray]
    ) -> list[Any]:
        """The value of each key (None: not memoisable), those not known computed in one call
        `compute(indices)` (a shapely array function: elementwise, the same value per pair)."""
        values = [None if k is None else self._relations.get(k) for k in keys]
        todo = [i for i, v in enumerate(values) if v is None]
        if todo:
            for i, value in zip(todo, compute(todo).tolist(), strict=True):
                values[i] = value
                if keys[i] is not None:
                    self._relations.put(keys[i], value)
        return values

    def clear(self) -> None:
        self._shapes.clear()
        self._relations.clear()


# one for all maps (keys hold their rail, so maps never share an entry): its bounds hold per process
GEOMETRY_MEMO = GeometryMemo()


@dataclass(eq=False)  # compared and hashed by identity: a key of GeometryMemo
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
    _cos: list[float] = field(init=False, repr=False)  # (P - 1,) np.cos of _headings
    _sin: list[float] = field(init=False, repr=False)  # (P - 1,) np.sin of _headings
    _xs: list[float] = field(init=False, repr=False)  # (P,)
    _ys: list[float] = field(init=False, repr=False)  # (P,)
    _tails: list[Bounds] | None = field(default=None, init=False, repr=False)  # (P,) of [k:]
    _idm_path: Rail | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        self._stations = self.stations.tolist()
        self._points = self.points.tolist()
        seg = np.diff(self.points, axis=0)
        headings = np.arctan2(seg[:, 1], seg[:, 0])  # (P - 1,)
        self._headings = headings.tolist()
        # box corners take np.cos / np.sin of a pose's heading, which is its segment's
        self._cos, self._sin = np.cos(headings).tolist(), np.sin(headings).tolist()
        self._xs, self._ys = self.points[:, 0].tolist(), self.points[:, 1].tolist()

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
        return self.pose_trig(s)[:3]

    def _segment(self, s: float) -> int:
        """Index k of the segment [k, k + 1] holding the clamped station s."""
        return min(max(bisect.bisect_right(self._stations, s) - 1, 0), len(self._points) - 2)

    def pose_trig(self, s: float) -> tuple[float, float, float, float, float]:
        """x, y, heading, cos(heading), sin(heading) at station s (clamped to the path)."""
        stations = self._stations
        s = min(max(float(s), 0.0), stations[-1])  # clamp, inlined (hot)
        k = min(max(bisect.bisect_right(stations, s) - 1, 0), len(stations) - 2)
        (x0, y0), (x1, y1) = self._points[k], self._points[k + 1]
        w = (s - stations[k]) / max(stations[k + 1] - stations[k], 1e-12)
        return x0 + w * (x1 - x0), y0 + w * (y1 - y0), self._headings[k], self._cos[k], self._sin[k]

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

    def centreline_bounds(self, start: float, end: float) -> Bounds:
        """A box holding `centreline(start, end)`: the vertices of the segments its ends lie on
        and all between (its interpolated ends lie on those segments), the 1 mm stub's tip."""
        start, end = self.clamp(start), self.clamp(end)
        k0, k1 = self._segment(start), self._segment(end) + 2
        if k1 == len(self._xs):  # to the end of the path: the leader search's path ahead
            x0, y0, x1, y1 = self._tail_bounds()[k0]
        else:  # a footprint's few metres of vertices
            xs, ys = self._xs[k0:k1], self._ys[k0:k1]
            x0, y0, x1, y1 = min(xs), min(ys), max(xs), max(ys)
        if end - start < 1e-6:
            x1 += 1e-3
        return x0, y0, x1, y1

    def _tail_bounds(self) -> list[Bounds]:
        """(P,) bounds of the vertices k onwards, for every k (computed on first use)."""
        if self._tails is None:
            lo = np.minimum.accumulate(self.points[::-1], axis=0)[::-1]  # (P, 2)
            hi = np.maximum.accumulate(self.points[::-1], axis=0)[::-1]  # (P, 2)
            self._tails = [tuple(b) for b in np.concatenate([lo, hi], 1).tolist()]  # type: ignore[misc]
        return self._tails  # type: ignore[return-value]


@dataclass
class MapRails:
    """What the builder needs from the map, built once per map."""

    lanes: np.ndarray  # (L,) lane polygons
    lane_ids: np.ndarray  # (L,)
    connectors: np.ndarray  # (C,) lane-connector polygons
    connector_ids: np.ndarray  # (C,)
    intersections: np.ndarray  # (I,) polygons
    rails: dict[int, Rail]
    memo: GeometryMemo  # the IDM agents' geometries (GEOMETRY_MEMO)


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
            memo=GEOMETRY_MEMO,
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


Corners = list[tuple[float, float]]


def box_corners(pose: tuple[float, float, float, float, float], length: float,
                width: float) -> Corners:  # fmt: skip
    """Corners FL, RL, RR, FR of a box at `pose` (x, y, heading, cos, sin): G.agent_corners'
    arithmetic, operation for operation, in Python floats (the same IEEE results, ~20x
    faster for one box than numpy on a (1, 5) array)."""
    x, y, _, cos, sin = pose
    half_l, half_w = length / 2.0, width / 2.0
    corners = []
    for lon_sign, lat_sign in ((1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)):
        lon, lat = half_l * lon_sign, half_w * lat_sign
        corners.append((x + lon * cos - lat * sin, y + lon * sin + lat * cos))
    return corners


def box_polygon(corners: Corners) -> shapely.Geometry:
    """shapely.Polygon(corners), through the array function (3x faster than from a list)."""
    return shapely.polygons(np.array(corners))  # (4, 2) -> a closed ring of 5


def corner_bounds(corners: Corners) -> Bounds:
    xs, ys = [c[0] for c in corners], [c[1] for c in corners]
    return min(xs), min(ys), max(xs), max(ys)


@dataclass
class IDMAgent:
    """nuplan idm_agent.py: longitudinal state along one rail. Pose and box are memoised per
    progress; the path ahead, its corridor and the projected footprint go through `memo`,
    shared by the agents of one map (build_agents), keyed by what determines them."""

    track: int  # column in the metric cache's agent arrays
    rail: Rail
    progress: float
    velocity: float
    length: float
    width: float
    target_velocity: float
    memo: GeometryMemo = field(default_factory=GeometryMemo, repr=False)

    _at: float = field(default=math.nan, init=False, repr=False)  # progress of the memos below
    _pose: tuple[float, float, float, float, float] = field(init=False, repr=False)
    _corners: tuple[Corners, Bounds] | None = field(default=None, init=False, repr=False)
    _box: shapely.Geometry | None = field(default=None, init=False, repr=False)

    def _moved(self) -> None:
        if self._at != self.progress:
            self._pose = self.rail.pose_trig(self.progress)
            self._corners = self._box = None
            self._at = self.progress

    def pose_tuple(self) -> tuple[float, float, float]:
        """x, y, heading at the current progress."""
        self._moved()
        return self._pose[:3]

    def corners(self) -> Corners:
        return self._corners_and_bounds()[0]

    def box_bounds(self) -> Bounds:
        return self._corners_and_bounds()[1]

    def _corners_and_bounds(self) -> tuple[Corners, Bounds]:
        self._moved()
        if self._corners is None:
            corners = box_corners(self._pose, self.length, self.width)
            self._corners = corners, corner_bounds(corners)
        return self._corners

    def box(self) -> shapely.Geometry:
        corners = self.corners()
        if self._box is None:
            self._box = box_polygon(corners)
        return self._box

    def path_ahead_key(self) -> Hashable:
        return "ahead", self.rail, self.progress

    def corridor_ahead_key(self) -> Hashable:
        return "corridor", self.rail, self.progress, self.width / 2

    def path_ahead(self) -> shapely.Geometry:
        """The path from the current progress to its end (the leader search's)."""
        rail, progress = self.rail, self.progress
        return self.memo.shape(self.path_ahead_key(),
                               lambda: rail.centreline(progress, rail.length))  # fmt: skip

    def corridor_ahead(self) -> shapely.Geometry:
        """path_ahead buffered by half the width with flat caps."""
        return self.memo.shape(
            self.corridor_ahead_key(),
            lambda: self.path_ahead().buffer(self.width / 2, cap_style="flat"),
        )

    def projected_footprint(self, headway: float) -> Occupant:
        """idm_agent.py::projected_footprint: the path from the rear to the front plus v x
        headway, buffered by half the width, united with the box; built when first needed."""
        rear = self.progress - self.length / 2
        ahead = self.progress + self.length / 2 + self.velocity * headway
        rail, half_width, corners, memo = self.rail, self.width / 2, self.corners(), self.memo
        bounds = hull(widened(rail.centreline_bounds(rear, ahead), half_width), self.box_bounds())
        key = ("footprint", rail, self.progress, self.velocity, headway, self.length, self.width)

        def build() -> shapely.Geometry:
            path = rail.corridor(rear, ahead, half_width)
            return shapely.union(path, box_polygon(corners))

        return Occupant(bounds, lambda: memo.shape(key, build), key)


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
    clipped = min(max(float(accel), -p.decel_max), p.accel_max)  # np.clip's value, NaN too
    agent.velocity = max(v + DT * clipped, 0.0)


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
    bounds: Bounds = field(init=False)

    def __post_init__(self) -> None:
        self.bounds = tuple(shapely.bounds(self.box).tolist())  # type: ignore[assignment]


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
                         limit, rails.memo)  # fmt: skip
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
    agent: IDMAgent, own: Occupant, occupancy: dict[object, Occupant], ego_state: np.ndarray,
    by_track: dict[int, IDMAgent], p: ReactiveParams,
) -> tuple[float, float, float]:  # fmt: skip
    """(gap, lead speed along the agent's heading, length_rear) as idm_agent_manager.py."""
    hit = _on_path(agent, [(k, o) for k, o in occupancy.items() if k != agent.track])
    if not hit:  # free road: the end of the path stops the agent
        return agent.rail.length - agent.progress, 0.0, agent.length / 2
    keyed = own.key is not None
    distances = agent.memo.relations(
        [("distance", own.key, o.key) if keyed and o.key is not None else None for _, o in hit],
        lambda todo: shapely.distance(own.geometry(), _geometries([hit[i][1] for i in todo])),
    )
    nearest = hit[int(np.argmin(distances))][0]
    heading = agent.pose_tuple()[2]
    if nearest == "ego":
        speed = float(np.hypot(ego_state[VEL_X], ego_state[VEL_Y]))
        relative = ego_state[HEADING] - heading
    else:
        lead = by_track[int(nearest)]
        speed, relative = lead.velocity, lead.pose_tuple()[2] - heading
    return float(np.min(distances)), speed * float(np.cos(normalize_angle(relative))), 0.0


def _geometries(occupants: list[Occupant]) -> np.ndarray:
    return np.array([o.geometry() for o in occupants], dtype=object)  # (n,)


def _on_path(
    agent: IDMAgent, occupants: list[tuple[object, Occupant]]
) -> list[tuple[object, Occupant]]:
    """The occupants meeting the agent's corridor ahead, in the given order.

    The flat-capped corridor lies within half the width of the path ahead, so only what is
    that near can meet it (dwithin, cheaper than buffering the corridor); and only what has
    its box that near the path's box can be that near (no geometry needed)."""
    reach = agent.width / 2 + 1e-6
    path_box = agent.rail.centreline_bounds(agent.progress, agent.rail.length)
    near = [(k, o) for k, o in occupants if not apart(o.bounds, path_box, reach)]
    if not near:
        return []
    ahead = agent.path_ahead_key()
    within = agent.memo.relations(
        [None if o.key is None else ("dwithin", o.key, ahead, reach) for _, o in near],
        lambda todo: shapely.dwithin(_geometries([near[i][1] for i in todo]),
                                     agent.path_ahead(), reach),  # fmt: skip
    )
    close = [near[i] for i, w in enumerate(within) if w]
    if not close:
        return []
    corridor = agent.corridor_ahead_key()
    meets = agent.memo.relations(
        [None if o.key is None else ("meets", o.key, corridor) for _, o in close],
        lambda todo: shapely.intersects(_geometries([close[i][1] for i in todo]),
                                        agent.corridor_ahead()),  # fmt: skip
    )
    return [c for c, m in zip(close, meets, strict=True) if m]


def _distance(pose: tuple[float, float, float], xy: tuple[float, float]) -> float:
    dx, dy = pose[0] - xy[0], pose[1] - xy[1]
    return math.sqrt(dx * dx + dy * dy)  # as np.linalg.norm, in Python floats


def ego_occupants(ego_states: np.ndarray) -> tuple[list[Occupant], list[tuple[float, float]]]:
    """ego_polygon and ego_center of every state of (T, 11), computed at once (the same
    elementwise arithmetic)."""
    polygons = shapely.polygons(G.ego_coords(ego_states)[:, :4])  # (T,)
    bounds = shapely.bounds(polygons).tolist()  # (T, 4)
    heading = ego_states[:, HEADING, None]  # (T, 1)
    offset = np.concatenate([np.cos(heading), np.sin(heading)], 1)  # (T, 2)
    centers = ego_states[:, :2] + PACIFICA.rear_axle_to_center * offset  # (T, 2)
    occupants = [Occupant.of(g, tuple(b)) for g, b in zip(polygons, bounds, strict=True)]  # type: ignore[arg-type]
    return occupants, [(x, y) for x, y in centers.tolist()]


def propagate(
    agents: list[IDMAgent], occupancy: dict[object, Occupant], ego_state: np.ndarray,
    ego: Occupant, center: tuple[float, float], p: ReactiveParams,
) -> list[IDMAgent]:  # fmt: skip
    """One 0.1 s step of idm_agent_manager.py::propagate_agents; returns the agents in range.
    `ego` holds ego_polygon(ego_state), `center` ego_center(ego_state)."""
    occupancy["ego"] = ego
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
    occupancy: dict[object, Occupant] = {a.track: Occupant.of(a.box()) for a in agents}
    egos, centers = ego_occupants(ego_states[: NUM_SIM_STEPS - 1])
    for step in range(1, NUM_SIM_STEPS):
        prev = step - 1
        agents = propagate(agents, occupancy, ego_states[prev], egos[prev], centers[prev], p)
        for a in agents:
            boxes[step, a.track] = [*a.pose_tuple(), a.length, a.width]
        if p.add_open_loop_parked_vehicles:
            for u in left:
                if u.eligible and not _meets_any(u, agents):
                    boxes[step, u.track] = cache.agent_boxes[0, u.track]
    return boxes


def _meets_any(u: Unsimulated, agents: list[IDMAgent]) -> bool:
    """Does u's box intersect an agent's box? (only those whose corners come near are built)"""
    return any(
        u.box.intersects(a.box())
        for a in agents
        if not apart(u.bounds, a.box_bounds(), 0.0)
    )


def reactive_cache(cache: MetricCache, map_api: MapAPI, ego_states: np.ndarray) -> MetricCache:
    """A copy of `cache` whose agents react to `ego_states` (for ScenePrep.from_cache)."""
    return dataclasses.replace(cache, agent_boxes=reactive_agent_boxes(cache, map_api, ego_states))
