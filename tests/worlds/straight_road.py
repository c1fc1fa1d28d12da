"""A hand-built straight road with an intersection, for metric tests and the benchmark.

Eastbound route: lane 11 (y in [-1.75, 1.75]) and lane 12 (left of it) in roadblock 1 for
x < 100; intersection 51 for x in [100, 130] with connector 31 (11 -> 21, signalised) and 32
(12 -> 22) in roadblock connector 41; lanes 21, 22 in roadblock 2 for x > 130. Westbound lane
13 / 23 (y in [5.25, 8.75]) in roadblocks 3 / 4 with connector 33 (23 -> 13). Off-road is
|y| beyond the road (y < -1.75 or y > 8.75) outside the intersection.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely

from flowdrive_pipeline.geometry import global_to_local
from flowdrive_pipeline.navsim import map_api as M
from flowdrive_pipeline.navsim.scene import Annotations, EgoStatus, Frame, Scene

LANE_WIDTH = 3.5
X_MIN, X_JUNCTION, X_EXIT, X_MAX = -300.0, 100.0, 130.0, 500.0
ROUTE = (1, 41, 2)
SPEED_LIMIT = 15.0


def _box(x0: float, x1: float, y0: float, y1: float) -> shapely.Polygon:
    return shapely.box(x0, y0, x1, y1)


def _line(x0: float, x1: float, y: float) -> shapely.LineString:
    xs = np.arange(x0, x1 + 1e-9, 0.5) if x1 > x0 else np.arange(x0, x1 - 1e-9, -0.5)
    return shapely.LineString(np.stack([xs, np.full(len(xs), y)], 1))


def _layer(name: str, fids: list[int], geoms: list, **columns: list) -> M.MapLayer:
    return M.MapLayer(
        name,
        np.asarray(fids, np.int64),
        np.asarray(geoms, dtype=object),
        {k: np.asarray(v) for k, v in columns.items()},
    )


def straight_road_map(name: str = "us-nv-las-vegas-strip") -> M.MapAPI:
    """The road described in the module docstring as a nuPlan-layer MapAPI."""
    h = LANE_WIDTH / 2
    ys = {11: 0.0, 12: LANE_WIDTH, 13: 2 * LANE_WIDTH, 21: 0.0, 22: LANE_WIDTH, 23: 2 * LANE_WIDTH}
    spans = {
        11: (X_MIN, X_JUNCTION),
        12: (X_MIN, X_JUNCTION),
        13: (X_JUNCTION, X_MIN),
        21: (X_EXIT, X_MAX),
        22: (X_EXIT, X_MAX),
        23: (X_MAX, X_EXIT),
    }
    groups = {11: 1, 12: 1, 13: 3, 21: 2, 22: 2, 23: 4}
    lanes = _layer(
        M.LANES,
        list(ys),
        [_box(min(spans[i]), max(spans[i]), ys[i] - h, ys[i] + h) for i in ys],
        lane_group_fid=[groups[i] for i in ys],
        speed_limit_mps=[SPEED_LIMIT] * 6,
    )
    blocks = _layer(
        M.LANE_GROUPS,
        [1, 2, 3, 4],
        [
            _box(X_MIN, X_JUNCTION, -h, LANE_WIDTH + h),
            _box(X_EXIT, X_MAX, -h, LANE_WIDTH + h),
            _box(X_MIN, X_JUNCTION, 2 * LANE_WIDTH - h, 2 * LANE_WIDTH + h),
            _box(X_EXIT, X_MAX, 2 * LANE_WIDTH - h, 2 * LANE_WIDTH + h),
        ],
    )
    conn = {31: (11, 21, 0.0, 41), 32: (12, 22, LANE_WIDTH, 41), 33: (23, 13, 2 * LANE_WIDTH, 42)}
    conn_lines = [
        _line(X_EXIT, X_JUNCTION, y) if c == 33 else _line(X_JUNCTION, X_EXIT, y)
        for c, (_, _, y, _) in conn.items()
    ]
    connectors = _layer(
        M.LANE_CONNECTORS,
        list(conn),
        conn_lines,
        exit_lane_fid=[v[0] for v in conn.values()],
        entry_lane_fid=[v[1] for v in conn.values()],
        lane_group_connector_fid=[v[3] for v in conn.values()],
        speed_limit_mps=[SPEED_LIMIT] * 3,
    )
    conn_polys = _layer(
        M.LANE_CONNECTOR_POLYGONS,
        [131, 132, 133],
        [_box(X_JUNCTION, X_EXIT, v[2] - h, v[2] + h) for v in conn.values()],
        lane_connector_fid=list(conn),
    )
    owners = list(ys) + list(conn)
    base_geoms = [_line(*spans[i], ys[i]) for i in ys] + conn_lines
    baselines = _layer(
        M.BASELINE_PATHS,
        list(range(200, 200 + len(owners))),
        base_geoms,
        lane_fid=[float(i) if i in ys else np.nan for i in owners],
        lane_connector_fid=[float(i) if i in conn else np.nan for i in owners],
    )
    intersections = _layer(
        M.INTERSECTIONS, [51], [_box(X_JUNCTION, X_EXIT, -h, 2 * LANE_WIDTH + h)]
    )
    rbc = _layer(
        M.LANE_GROUP_CONNECTORS,
        [41, 42],
        [intersections.geometry[0]] * 2,
        from_lane_group_fid=[1, 4],
        to_lane_group_fid=[2, 3],
        intersection_fid=[51, 51],
    )
    layers = [
        lanes,
        blocks,
        connectors,
        conn_polys,
        baselines,
        intersections,
        rbc,
        M.MapLayer.empty(M.CARPARK_AREAS),
    ]
    return M.MapAPI(name, {layer.name: layer for layer in layers})


@dataclass(frozen=True)
class Track:
    """An object moving at constant velocity (global frame) from pose (x, y, heading) at t = 0."""

    token: str
    name: str
    x: float
    y: float
    heading: float = 0.0
    speed: float = 0.0
    length: float = 4.5
    width: float = 2.0
    decel: float = 0.0  # m/s^2 until stopped

    def pose(self, t: float) -> np.ndarray:
        stop_t = self.speed / self.decel if self.decel > 0 else np.inf
        tt = min(t, stop_t) if t > 0 else t
        dist = self.speed * tt - 0.5 * self.decel * tt**2 * (t > 0)
        return np.array(
            [
                self.x + dist * np.cos(self.heading),
                self.y + dist * np.sin(self.heading),
                self.heading,
            ]
        )

    def velocity(self, t: float) -> float:
        return max(self.speed - self.decel * max(t, 0.0), 0.0) if self.decel > 0 else self.speed


@dataclass
class SceneSpec:
    """Ego at (x, y, heading) with `speed` at t = 0 moving at constant speed (history and, unless
    `human_future` (10, 3) global poses is given, future)."""

    x: float = 0.0
    y: float = 0.0
    heading: float = 0.0
    speed: float = 10.0
    tracks: list[Track] = field(default_factory=list)
    red_connectors: tuple[int, ...] = ()
    human_future: np.ndarray | None = None
    token: str = "scene0"
    log_name: str = "log0"
    previous_token: str | None = None
    t0_us: int = 1_000_000_000


def make_scene(spec: SceneSpec) -> Scene:
    """A 4 + 10 frame Scene for `spec` at 2 Hz."""
    times = (np.arange(14) - 3) * 0.5
    direction = np.array([np.cos(spec.heading), np.sin(spec.heading)])
    frames = []
    for k, t in enumerate(times):
        if t > 0 and spec.human_future is not None:
            pose = np.asarray(spec.human_future[k - 4], float)
            speed = spec.speed
        else:
            pose = np.array(
                [*(np.array([spec.x, spec.y]) + direction * spec.speed * t), spec.heading]
            )
            speed = spec.speed
        boxes, names, vels, ids = [], [], [], []
        for track in spec.tracks:
            local = global_to_local(track.pose(t), pose)
            boxes.append([local[0], local[1], 0.0, track.length, track.width, 1.5, local[2]])
            v = track.velocity(t)
            rel = np.array([np.cos(track.heading - pose[2]), np.sin(track.heading - pose[2])]) * v
            names.append(track.name)
            vels.append([rel[0], rel[1], 0.0])
            ids.append(track.token)
        ann = (
            Annotations(
                np.asarray(boxes, float).reshape(-1, 7),
                tuple(names),
                np.asarray(vels, float).reshape(-1, 3),
                tuple(ids),
            )
            if boxes
            else Annotations.empty()
        )
        lights = tuple((c, True) for c in spec.red_connectors)
        token = spec.token if k == 3 else f"{spec.token}_f{k}"
        frames.append(
            Frame(
                token=token,
                timestamp=spec.t0_us + int(t * 1e6),
                log_name=spec.log_name,
                scene_token=spec.token,
                map_name="us-nv-las-vegas-strip",
                roadblock_ids=ROUTE,
                traffic_lights=lights,
                ego=EgoStatus(pose, np.array([speed, 0.0]), np.zeros(2), np.array([0, 1, 0, 0.0])),
                annotations=ann,
                lidar_path=None,
            )
        )
    return Scene(
        spec.token,
        spec.log_name,
        "us-nv-las-vegas-strip",
        "test",
        tuple(frames),
        previous_token=spec.previous_token,
    )


def constant_velocity_poses(speed: float, num: int = 8, lateral: float = 0.0) -> np.ndarray:
    """(num, 3) ego-frame poses straight ahead at `speed`, optionally `lateral` m to the left."""
    t = np.arange(1, num + 1) * 0.5
    return np.stack([speed * t, np.full(num, lateral), np.zeros(num)], 1)
