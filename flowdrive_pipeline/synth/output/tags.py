"""Scenario tags of every scene of a log, read from what the log records in its 4 s future.

    tags = log_scene_tags(read_log(path), build_network(location))   # token -> ["cut_in", ...]

Tags come from the logged frames (ego poses, annotated boxes, velocities, track tokens, route)
and the map, never from what the generator meant to happen, so a tag is true of the data: a cut-in
the generator started but the log does not show (the gap closed, the car stayed) is not tagged.
The window is the scene's current frame and the 8 frames after it (4 s, the scored horizon).

Interactive tags (something the planner must react to):
  cut_in               a moving vehicle enters the ego's lane from a neighbouring lane, ahead of
                       the ego (rear axle to its centre 4-40 m) while the ego keeps its lane
  lead_brake           a vehicle ahead on the ego's path (within 45 m, in a lane the ego's
                       centre is in during the window: its own, the one it changes to, a
                       junction's exit lane) slows by >= 3 m/s^2 between two frames
  jaywalker            a pedestrian inside a driving lane outside any crosswalk, 0-50 m ahead
  occluded_pedestrian  such a jaywalker that at the current frame is hidden from the ego's roof
                       by a vehicle box (2-D line of sight)
  blocked_lane         a cone / barrier, or a vehicle standing the whole window with no vehicle
                       or pedestrian just ahead of it and >= 20 m before its lane's end, inside a
                       lane of the ego's route 0-60 m ahead
  unprotected_left     the ego drives a left-turn connector while the opposite approach is not
                       red and one of its vehicles is in the junction or coming (moving, within
                       120 m of the junction centre)
  carpark_exit         a vehicle moves out of a carpark area (parking strip or lot) into a lane
                       within 50 m of the ego
Manoeuvre tags: `turn` (the ego drives a left or right turn connector), `lane_change` (the ego's
centre moves into a neighbouring lane of its roadblock). When none applies: `stop` (the ego
moves < 2 m in the window) or `cruise`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely

from flowdrive_pipeline.geometry import PACIFICA, box_corners, global_to_local, local_to_global
from flowdrive_pipeline.navsim import map_api as layers
from flowdrive_pipeline.navsim.scene import NUM_FUTURE_FRAMES, NUM_HISTORY_FRAMES, Frame
from flowdrive_pipeline.synth.map.roads import RoadNetwork

WINDOW = 8  # future frames tagged (4 s at 2 Hz)
INTERACTIVE_TAGS = (
    "cut_in",
    "lead_brake",
    "jaywalker",
    "occluded_pedestrian",
    "blocked_lane",
    "unprotected_left",
    "carpark_exit",
)
MANOEUVRE_TAGS = ("turn", "lane_change")
TAGS = (*INTERACTIVE_TAGS, *MANOEUVRE_TAGS, "cruise", "stop")
HARD_BRAKE = 3.0  # m/s^2 between two 2 Hz frames
CUT_IN_REACH = 40.0  # m, rear axle to the cutting vehicle's centre
EXIT_REACH = 50.0  # m from the ego where a car leaving a carpark counts
ONCOMING_REACH = 120.0  # m from the junction centre: oncoming traffic the left turn crosses
MOVING = 1.0  # m/s
SENSOR_HEIGHT_OFFSET = 1.5  # m forward of the rear axle: roof LiDAR / front camera, as seen in 2-D


@dataclass(frozen=True)
class MapIndex:
    """Point-in-area lookups of one town: lanes, carparks, crosswalks, junctions."""

    lane_fids: np.ndarray  # (L,) lane fid per lane polygon
    lanes: shapely.STRtree
    carparks: shapely.STRtree
    crosswalks: shapely.STRtree
    turn_of_group: dict[int, str]  # roadblock-connector group -> left / right / straight
    connector_of_group: dict[int, int]  # group -> one of its connectors (junction, arm)
    group_of_lane: dict[int, int]  # lane fid -> its roadblock

    def lane_of(self, xy: np.ndarray) -> np.ndarray:
        """(N,) lane fid under each point (N, 2), -1 where none."""
        out = np.full(len(xy), -1, dtype=np.int64)
        if len(xy):
            hit, tree = self.lanes.query(shapely.points(xy), predicate="within")
            out[hit] = self.lane_fids[tree]
        return out

    @staticmethod
    def inside(tree: shapely.STRtree, xy: np.ndarray) -> np.ndarray:
        out = np.zeros(len(xy), dtype=bool)
        if len(xy):
            hit, _ = tree.query(shapely.points(xy), predicate="within")
            out[hit] = True
        return out


def map_index(network: RoadNetwork) -> MapIndex:
    """The index of a town (built once per location and process)."""
    if network.location not in _INDEX:
        _INDEX[network.location] = _build_index(network)
    return _INDEX[network.location]


_INDEX: dict[str, MapIndex] = {}


def _build_index(network: RoadNetwork) -> MapIndex:
    lanes = network.lanes
    api = network.map_api
    turn_of_group, connector_of_group = {}, {}
    for c in network.connectors:
        turn_of_group[c.group] = c.turn
        connector_of_group.setdefault(c.group, c.fid)
    return MapIndex(
        np.array([lane.fid for lane in lanes]),
        shapely.STRtree([lane.polygon for lane in lanes]),
        shapely.STRtree(list(api.layer(layers.CARPARK_AREAS).geometry)),
        shapely.STRtree([g.buffer(0.5) for g in api.layer(layers.CROSSWALKS).geometry]),
        turn_of_group,
        connector_of_group,
        {lane.fid: lane.group for lane in lanes},
    )


@dataclass
class Tracks:
    """Every annotated agent of a log as (T, K) arrays, NaN where a track is not annotated."""

    ids: list[str]
    names: list[str]
    xy: np.ndarray  # (T, K, 2) global box centre
    yaw: np.ndarray  # (T, K)
    speed: np.ndarray  # (T, K)
    size: np.ndarray  # (K, 2) length, width
    lane: np.ndarray  # (T, K) lane fid, -1 off lanes / not annotated
    in_carpark: np.ndarray  # (T, K) bool
    in_crosswalk: np.ndarray  # (T, K) bool

    def present(self, t: int) -> np.ndarray:
        return ~np.isnan(self.xy[t, :, 0])


def collect_tracks(frames: Sequence[Frame], index: MapIndex) -> Tracks:
    ids: dict[str, int] = {}
    names: list[str] = []
    sizes: list[np.ndarray] = []
    rows = []
    for t, frame in enumerate(frames):
        ann = frame.annotations
        if not len(ann.boxes):
            continue
        glob = local_to_global(ann.boxes[:, [0, 1, 6]], frame.ego.pose)  # (N, 3)
        for n, tok in enumerate(ann.track_tokens):
            if tok not in ids:
                ids[tok] = len(ids)
                names.append(ann.names[n])
                sizes.append(ann.boxes[n, 3:5])
            speed = float(np.hypot(*ann.velocity_3d[n, :2]))
            rows.append((t, ids[tok], *glob[n], speed))
    n_t, n_k = len(frames), len(ids)
    xy = np.full((n_t, n_k, 2), np.nan)
    yaw = np.full((n_t, n_k), np.nan)
    speed = np.full((n_t, n_k), np.nan)
    if rows:
        r = np.array(rows)
        t_i, k_i = r[:, 0].astype(int), r[:, 1].astype(int)
        xy[t_i, k_i], yaw[t_i, k_i], speed[t_i, k_i] = r[:, 2:4], r[:, 4], r[:, 5]
    flat = xy.reshape(-1, 2)
    ok = ~np.isnan(flat[:, 0])
    lane = np.full(len(flat), -1, dtype=np.int64)
    carpark = np.zeros(len(flat), dtype=bool)
    crosswalk = np.zeros(len(flat), dtype=bool)
    lane[ok] = index.lane_of(flat[ok])
    carpark[ok] = MapIndex.inside(index.carparks, flat[ok])
    crosswalk[ok] = MapIndex.inside(index.crosswalks, flat[ok])
    shape = (n_t, n_k)
    return Tracks(
        list(ids),
        names,
        xy,
        yaw,
        speed,
        np.array(sizes).reshape(-1, 2),
        lane.reshape(shape),
        carpark.reshape(shape),
        crosswalk.reshape(shape),
    )


@dataclass
class EgoTrack:
    pose: np.ndarray  # (T, 3) rear axle
    lane: np.ndarray  # (T,) lane fid under the box centre, -1 none
    group: np.ndarray  # (T,) roadblock / connector group the route starts with
    route: list[set[int]]  # (T,) route roadblock ids of each frame
    red: list[set[int]]  # (T,) lane connectors whose light is red


def collect_ego(frames: Sequence[Frame], index: MapIndex) -> EgoTrack:
    pose = np.stack([f.ego.pose for f in frames])
    centre = pose[:, :2] + PACIFICA.rear_axle_to_center * np.stack(
        [np.cos(pose[:, 2]), np.sin(pose[:, 2])], -1
    )
    routes = [{int(r) for r in f.roadblock_ids} for f in frames]
    group = np.array([int(f.roadblock_ids[0]) if f.roadblock_ids else -1 for f in frames])
    red = [{int(c) for c, is_red in f.traffic_lights if is_red} for f in frames]
    return EgoTrack(pose, index.lane_of(centre), group, routes, red)


@dataclass
class LogView:
    """A log's tracks and ego, with every track also in the ego frame of each frame."""

    network: RoadNetwork
    index: MapIndex
    tracks: Tracks
    ego: EgoTrack
    local: np.ndarray  # (T, K, 2) track centres in the ego (rear-axle) frame of frame t
    is_vehicle: np.ndarray  # (K,)
    is_pedestrian: np.ndarray  # (K,)
    is_static: np.ndarray  # (K,) cones and barriers

    @classmethod
    def of(cls, frames: Sequence[Frame], network: RoadNetwork) -> LogView:
        index = map_index(network)
        tracks, ego = collect_tracks(frames, index), collect_ego(frames, index)
        local = np.stack([global_to_local(tracks.xy[t], ego.pose[t]) for t in range(len(frames))])
        names = np.array(tracks.names, dtype=object)
        return cls(
            network,
            index,
            tracks,
            ego,
            local.reshape(len(frames), -1, 2),
            names == "vehicle",
            names == "pedestrian",
            np.isin(names, ["traffic_cone", "barrier"]),
        )

    def neighbours(self, lane: int) -> set[int]:
        if lane < 0:
            return set()
        seg = self.network.segments[lane]
        return {f for f in (seg.left, seg.right) if f is not None}


def _cut_in(view: LogView, window: range) -> bool:
    tr, ego, x = view.tracks, view.ego, view.local[..., 0]
    for t1 in window[1:]:
        into = (
            view.is_vehicle
            & (tr.lane[t1] == ego.lane[t1])
            & (ego.lane[t1] >= 0)
            & (x[t1] > 4.0)
            & (x[t1] < CUT_IN_REACH)
            & (tr.speed[t1] > MOVING)
        )
        for t0 in window:
            if t0 >= t1 or ego.lane[t0] != ego.lane[t1]:
                continue
            beside = np.isin(tr.lane[t0], list(view.neighbours(int(ego.lane[t0])))) & (x[t0] > -8.0)
            if (into & beside).any():
                return True
    return False


def _lead_brake(view: LogView, window: range) -> bool:
    """The lanes of the whole window, not the frame's: while the ego changes lanes, or crosses a
    junction, the car it follows is in a lane its centre reaches only later."""
    tr, ego, x = view.tracks, view.ego, view.local[..., 0]
    lanes = ego.lane[list(window)]
    path = lanes[lanes >= 0]
    for t in window[:-1]:
        lead = view.is_vehicle & np.isin(tr.lane[t], path)
        lead &= (x[t] > 0.0) & (x[t] < 45.0)
        drop = tr.speed[t] - tr.speed[t + 1]  # NaN where the track leaves: no hit
        if (lead & (drop >= HARD_BRAKE * 0.5)).any():
            return True
    return False


def _jaywalkers(view: LogView, window: range) -> np.ndarray:
    """(K,) pedestrians on a driving lane outside crosswalks, 0-50 m ahead, in the window."""
    tr, loc = view.tracks, view.local
    hit = np.zeros(len(tr.ids), dtype=bool)
    for t in window:
        on_road = (tr.lane[t] >= 0) & ~tr.in_crosswalk[t]
        ahead = (loc[t, :, 0] > 0.0) & (loc[t, :, 0] < 50.0) & (np.abs(loc[t, :, 1]) < 20.0)
        hit |= view.is_pedestrian & on_road & ahead
    return hit


def _occluded(view: LogView, t: int, walkers: np.ndarray) -> bool:
    """Any of `walkers` annotated at frame t with a vehicle box across the ego's sight line."""
    tr = view.tracks
    seen = walkers & tr.present(t)
    blockers = view.is_vehicle & tr.present(t)
    if not seen.any() or not blockers.any():
        return False
    pose = view.ego.pose[t]
    eye = pose[:2] + SENSOR_HEIGHT_OFFSET * np.array([np.cos(pose[2]), np.sin(pose[2])])
    boxes = np.column_stack([tr.xy[t, blockers], tr.yaw[t, blockers]])
    polys = shapely.polygons(box_corners(boxes, tr.size[blockers, 0], tr.size[blockers, 1]))
    tree = shapely.STRtree(polys)
    for xy in tr.xy[t, seen]:
        sight = shapely.LineString([eye, xy])
        if len(tree.query(sight, predicate="intersects")):
            return True
    return False


def _blocked_lane(view: LogView, window: range) -> bool:
    tr, ego, loc = view.tracks, view.ego, view.local
    c, w = window[0], list(window)
    route = ego.route[c]
    lane_of = tr.lane[c]
    in_route = np.array(
        [view.index.group_of_lane.get(int(f), -1) in route for f in lane_of], dtype=bool
    )
    ahead = (loc[c, :, 0] > 0.0) & (loc[c, :, 0] < 60.0)
    cones = view.is_static & (lane_of >= 0)
    standing = view.is_vehicle & (lane_of >= 0) & np.all(tr.speed[w] < 0.3, axis=0)
    candidates = np.flatnonzero((cones | standing) & in_route & ahead)
    return any(cones[k] or _stands_free(view, c, int(k)) for k in candidates)


def _stands_free(view: LogView, t: int, k: int) -> bool:
    """A standing vehicle that waits for nothing: no agent within 12 m ahead in its lane and
    >= 20 m from its lane's end (queues at stop lines, cars yielding to pedestrians excluded)."""
    tr = view.tracks
    lane = view.network.segments[int(tr.lane[t, k])]
    if np.linalg.norm(tr.xy[t, k] - lane.line.points[-1]) < 20.0:
        return False
    h = tr.yaw[t, k]
    rel = (tr.xy[t] - tr.xy[t, k]) @ np.array([np.cos(h), np.sin(h)])  # (K,) along its heading
    dist = np.linalg.norm(tr.xy[t] - tr.xy[t, k], axis=1)
    others = (view.is_vehicle | view.is_pedestrian) & tr.present(t)
    others[k] = False
    return not (others & (rel > 0.0) & (dist < 12.0 + tr.size[k, 0] / 2)).any()


def _ego_connectors(view: LogView, window: range) -> list[int]:
    """One connector of each roadblock connector the ego is on in the window, in order."""
    seen: list[int] = []
    for t in window:
        conn = view.index.connector_of_group.get(int(view.ego.group[t]))
        if conn is not None and conn not in seen:
            seen.append(conn)
    return seen


def _unprotected_left(view: LogView, window: range) -> bool:
    tr = view.tracks
    for conn_fid in _ego_connectors(view, window):
        conn = view.network.segments[conn_fid]
        if conn.turn != "left":
            continue
        junction = view.network.junctions[conn.junction]
        lanes = junction.incoming.get((conn.arm + 2) % 4, [])
        if not lanes:
            continue
        opposite = [c for f in lanes for c in view.network.segments[f].successors]
        facing = conn.arm * np.pi / 2.0  # heading of traffic coming from the opposite arm
        for t in window:
            if all(c in view.ego.red[t] for c in opposite):
                continue  # the opposite approach has red: a protected turn
            coming = np.isin(tr.lane[t], lanes) & (tr.speed[t] > MOVING)
            near = np.linalg.norm(tr.xy[t] - junction.centre, axis=1) < ONCOMING_REACH
            in_box = np.all(np.abs(tr.xy[t] - junction.centre) < 15.0, axis=1) & (
                np.cos(tr.yaw[t] - facing) > 0.8
            )
            if (view.is_vehicle & ((coming & near) | in_box)).any():
                return True
    return False


def _carpark_exit(view: LogView, window: range) -> bool:
    tr = view.tracks
    w = list(window)
    was_parked = np.zeros(len(tr.ids), dtype=bool)
    for t in w:
        near = np.linalg.norm(tr.xy[t] - view.ego.pose[t, :2], axis=1) < EXIT_REACH
        out = view.is_vehicle & (tr.lane[t] >= 0) & ~tr.in_carpark[t] & near
        if (out & was_parked).any():
            return True
        was_parked |= view.is_vehicle & tr.in_carpark[t]
    return False


def _ego_turns(view: LogView, window: range) -> bool:
    return any(
        view.network.segments[c].turn in ("left", "right") for c in _ego_connectors(view, window)
    )


def _ego_lane_change(view: LogView, window: range) -> bool:
    lanes = view.ego.lane[list(window)]
    return any(
        int(b) in view.neighbours(int(a)) for a, b in zip(lanes[:-1], lanes[1:], strict=True)
    )


def scene_tags(view: LogView, current: int) -> list[str]:
    """Tags of the scene whose current frame is `current` (its 4 s future window)."""
    window = range(current, min(current + WINDOW + 1, len(view.ego.pose)))
    walkers = _jaywalkers(view, window)
    found = {
        "cut_in": _cut_in(view, window),
        "lead_brake": _lead_brake(view, window),
        "jaywalker": bool(walkers.any()),
        "occluded_pedestrian": bool(walkers.any()) and _occluded(view, current, walkers),
        "blocked_lane": _blocked_lane(view, window),
        "unprotected_left": _unprotected_left(view, window),
        "carpark_exit": _carpark_exit(view, window),
        "turn": _ego_turns(view, window),
        "lane_change": _ego_lane_change(view, window),
    }
    tags = [tag for tag, hit in found.items() if hit]
    if not tags:
        moved = np.linalg.norm(view.ego.pose[window[-1], :2] - view.ego.pose[current, :2])
        tags = ["stop" if moved < 2.0 else "cruise"]
    return tags


def log_scene_tags(frames: Sequence[Frame], network: RoadNetwork) -> dict[str, list[str]]:
    """Tags of every scene of a log (NAVSIM scenes: 4 history, 10 future frames)."""
    view = LogView.of(frames, network)
    last = len(frames) - NUM_FUTURE_FRAMES
    return {frames[c].token: scene_tags(view, c) for c in range(NUM_HISTORY_FRAMES - 1, last)}


def tag_counts(summaries: Sequence[dict]) -> dict[str, dict[str, int]]:
    """Scenes per tag and per data split (`trainval`, `test`), from per-log summaries with
    `split` and `scene_tags`; `scenes` counts all, `interactive` those with such a tag."""
    out: dict[str, dict[str, int]] = {}
    for summary in summaries:
        counts = out.setdefault(
            summary["split"], {"scenes": 0, "interactive": 0, **dict.fromkeys(TAGS, 0)}
        )
        for tags in summary["scene_tags"].values():
            counts["scenes"] += 1
            counts["interactive"] += any(t in INTERACTIVE_TAGS for t in tags)
            for tag in tags:
                counts[tag] += 1
    return out
