"""The scorer's proposal-independent arrays: one scene's (`ScenePrep`) and several scenes' stacked
for one batched scoring pass (`SceneBatch`).

Scoring a log's scenes one by one costs ~1,900 numpy / shapely calls per scene on arrays of a
few proposals x 41 steps, so the per-call overhead dominates; a `SceneBatch` lets each call
cover every scene. Tracks are concatenated along N with the scene each belongs to (a proposal
is only ever paired with its own scene's tracks); map polygons are padded per scene.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np
import shapely

from flowdrive_pipeline.metric_cache.cache import INTERSECTION, NUM_AGENT_TYPES, MetricCache
from flowdrive_pipeline.pdm import geometry_ops as G

STOPPED_TRACK_SPEED = 5e-2  # nuplan is_track_stopped


@dataclass
class TrackArrays:
    """The tracks' arrays the scorer reads: time-major (T, N, ...) or per track (N,)."""

    corners: np.ndarray  # (T, N, 4, 2) agent corners, NaN where absent
    centers: np.ndarray  # (T, N, 2)
    present: np.ndarray  # (T, N) bool (less the log-replay t = 0 overlaps, if log_replay)
    radius: np.ndarray  # (N,) half diagonal
    inner_radius: np.ndarray  # (N,) half of the shorter side
    is_agent: np.ndarray  # (N,) bool: VEHICLE, PEDESTRIAN, BICYCLE, EGO
    stopped: np.ndarray  # (N,) bool: nuplan is_track_stopped on the first frame

    def track_arrays(self) -> dict[str, np.ndarray]:
        """TrackArrays' fields by name (no copies), to build another track-holding class."""
        return {f.name: getattr(self, f.name) for f in fields(TrackArrays)}


@dataclass
class ScenePrep(TrackArrays):
    """Proposal-independent arrays of one MetricCache, built once per scene."""

    intersections: np.ndarray  # (I,) polygons
    route_lanes: np.ndarray  # (R,) on-route lane / connector polygons
    lane_polygons: np.ndarray  # (M,) lane and connector polygons
    drivable: np.ndarray  # (D,) ROADBLOCK / INTERSECTION / CARPARK polygons
    drivable_kinds: np.ndarray  # (D,)
    lane_on_route: np.ndarray  # (M,) bool
    centerline: G.Polyline | None = None
    red_polygons: list[tuple[shapely.Geometry, np.ndarray]] = field(default_factory=list)

    @classmethod
    def from_cache(cls, cache: MetricCache, log_replay: bool = True) -> ScenePrep:
        """The scene's arrays for scoring against `cache.agent_boxes` as they are.

        log_replay=True: navsim's non-reactive policy, which removes every track whose box meets
        the ego's at t = 0 from all frames (log_replay_traffic_agents.py,
        LogReplayTrafficAgents.simulate_environment: `colliding_agents`). log_replay=False: a
        reactive policy (the boxes of metrics/reactive_traffic.py::reactive_cache), whose step 0
        is `metric_cache.current_tracked_objects` unfiltered and whose later steps are the
        simulated and log-replayed tracks, nothing removed (abstract_traffic_agents_policy.py,
        AbstractTrafficAgentsPolicy.simulate_environment: `return
        metric_cache.current_tracked_objects + future_detections_tracks`): a track the ego
        starts overlapping is scored as a collision there, for the agent and PDM-Closed alike.
        """
        tracks = Tracks.of([cache], log_replay)
        prepare_map([cache])
        on_route = np.isin(cache.lane_ids, cache.route_lane_ids)  # cache.on_route_lane_polygons
        return cls(
            **tracks.track_arrays(),
            intersections=cache.drivable_polygons[cache.drivable_kinds == INTERSECTION],
            route_lanes=cache.lane_polygons[on_route],
            lane_polygons=cache.lane_polygons,
            drivable=cache.drivable_polygons,
            drivable_kinds=cache.drivable_kinds,
            lane_on_route=on_route,
            red_polygons=red_lights(cache),
            centerline=G.shared_polyline(cache.centerline),
        )


@dataclass
class Tracks(TrackArrays):
    """The tracks of S scenes, concatenated along N."""

    track_scene: np.ndarray  # (N,) the scene of each track

    @classmethod
    def of(cls, caches: list[MetricCache], log_replay: bool) -> Tracks:
        """ScenePrep.from_cache's track arrays, every scene's in one pass (elementwise per
        track, so each track's values are those of its scene built alone)."""
        boxes = np.concatenate([c.agent_boxes for c in caches], 1)  # (T, N, 5)
        owner = np.repeat(np.arange(len(caches)), [c.agent_boxes.shape[1] for c in caches])
        present = ~np.isnan(boxes[..., 0])
        corners = G.agent_corners(np.nan_to_num(boxes))
        corners[~present] = np.nan
        if log_replay:
            egos = np.stack([c.ego_state[:3] for c in caches])  # (S, 3)
            present = present & ~_overlapping_at_start(egos, owner, corners[0], present[0])[None]
        types = np.concatenate([c.agent_types for c in caches])
        speed = np.concatenate([c.agent_speed for c in caches])
        tracked = boxes.shape[1] > 0
        return cls(
            corners=corners,
            centers=boxes[..., :2],
            present=present,
            # sizes from any step: a track need not exist at t = 0
            radius=G.bounding_radius(np.nanmax(boxes[:, :, 3], 0), np.nanmax(boxes[:, :, 4], 0))
            if tracked
            else np.zeros(0),
            inner_radius=np.nanmin(boxes[:, :, 3:5], axis=(0, 2)) / 2.0
            if tracked
            else np.zeros(0),
            is_agent=types < NUM_AGENT_TYPES,
            stopped=(types >= NUM_AGENT_TYPES) | (speed <= STOPPED_TRACK_SPEED),
            track_scene=owner,
        )


def _overlapping_at_start(
    ego_poses: np.ndarray, owner: np.ndarray, corners0: np.ndarray, present0: np.ndarray
) -> np.ndarray:
    """log_replay_traffic_agents.py: tracks (N,) intersecting their scene's ego box at t = 0
    (ego_poses (S, 3)) are removed."""
    state = np.zeros((len(ego_poses), 11))
    state[:, :3] = ego_poses
    ego = G.ego_coords(state)[:, :4]  # (S, 4, 2)
    hit = np.zeros(len(present0), bool)
    idx = np.flatnonzero(present0)
    hit[idx] = G.boxes_intersect(ego[owner[idx]], corners0[idx])
    return hit


def prepare_map(caches: list[MetricCache]) -> None:
    """Prepare every map polygon of the scenes (in one shapely call; the scenes of a shard share
    their polygons, and prepared ones are skipped)."""
    polygons = [
        np.asarray(p, dtype=object).reshape(-1)
        for c in caches
        for p in (c.lane_polygons, c.drivable_polygons, c.light_polygons)
    ]
    G.prepare_all(np.concatenate(polygons) if polygons else np.zeros(0, object))


def red_lights(cache: MetricCache) -> list[tuple[shapely.Geometry, np.ndarray]]:
    """(polygon, (T,) red) of the scene's lights that are red at some step."""
    return [
        (cache.light_polygons[i], cache.red_light_mask[:, i])
        for i in np.flatnonzero(cache.red_light_mask.any(0))
    ]


@dataclass
class PolygonSet:
    """Per-scene polygon lists padded to one width: (S, G) objects (None as padding) and their
    (S, G, 4) bounds (NaN as padding, so no bounds test ever passes there)."""

    polygons: np.ndarray  # (S, G) object
    bounds: np.ndarray  # (S, G, 4) x0, y0, x1, y1

    @classmethod
    def of(cls, per_scene: list[np.ndarray]) -> PolygonSet:
        width = max((len(p) for p in per_scene), default=0)
        polygons = np.full((len(per_scene), width), None, dtype=object)
        for s, scene in enumerate(per_scene):
            polygons[s, : len(scene)] = scene
        return cls(polygons, shapely.bounds(polygons).reshape(len(per_scene), width, 4))


def _padded(per_scene: list[np.ndarray], width: int, fill: object) -> np.ndarray:
    """(S, width) rows of per-scene values, `fill` after each scene's own."""
    dtype = per_scene[0].dtype if per_scene else np.float64
    out = np.full((len(per_scene), width), fill, dtype=dtype)
    for s, values in enumerate(per_scene):
        out[s, : len(values)] = values
    return out


@dataclass
class SceneBatch(Tracks):
    """S scenes' ScenePreps stacked: tracks (T, N) concatenated over scenes with `track_scene`
    (N = all scenes' tracks), map polygons padded per scene. A batch's proposals are S blocks of
    B rows (scene-major)."""

    num_scenes: int
    drivable: PolygonSet  # (S, D)
    drivable_kinds: np.ndarray  # (S, D) int, -1 as padding
    lanes: PolygonSet  # (S, M) lane and connector polygons
    lane_on_route: np.ndarray  # (S, M) bool, False as padding
    red_polygons: list[list[tuple[shapely.Geometry, np.ndarray]]]  # per scene
    centerlines: list[G.Polyline | None]  # per scene

    @classmethod
    def of(cls, preps: list[ScenePrep]) -> SceneBatch:
        """Stack scenes scored over the same T steps."""
        steps = {p.present.shape[0] for p in preps}
        if len(steps) > 1:
            raise ValueError(f"scenes of one batch need the same number of steps, got {steps}")
        sizes = [p.present.shape[1] for p in preps]
        per_scene = [p.track_arrays() for p in preps]
        # time-major arrays (T, N, ...) join along N = axis 1, per-track ones (N,) along axis 0
        joined = {name: np.concatenate([a[name] for a in per_scene], 0 if first.ndim == 1 else 1)
                  for name, first in per_scene[0].items()}  # fmt: skip
        tracks = Tracks(**joined, track_scene=np.repeat(np.arange(len(preps)), sizes))
        return cls._assemble(
            tracks,
            drivable=[p.drivable for p in preps],
            drivable_kinds=[p.drivable_kinds for p in preps],
            lanes=[p.lane_polygons for p in preps],
            lane_on_route=[p.lane_on_route for p in preps],
            red_polygons=[p.red_polygons for p in preps],
            centerlines=[p.centerline for p in preps],
        )

    @classmethod
    def from_caches(cls, caches: list[MetricCache], log_replay: bool = True) -> SceneBatch:
        """SceneBatch.of([ScenePrep.from_cache(c, log_replay) for c in caches]), the tracks of
        all scenes prepared in one pass."""
        tracks = Tracks.of(caches, log_replay)
        prepare_map(caches)
        return cls._assemble(
            tracks,
            drivable=[c.drivable_polygons for c in caches],
            drivable_kinds=[c.drivable_kinds for c in caches],
            lanes=[c.lane_polygons for c in caches],
            lane_on_route=[np.isin(c.lane_ids, c.route_lane_ids) for c in caches],
            red_polygons=[red_lights(c) for c in caches],
            centerlines=[G.shared_polyline(c.centerline) for c in caches],
        )

    @classmethod
    def _assemble(
        cls,
        tracks: Tracks,
        drivable: list[np.ndarray],
        drivable_kinds: list[np.ndarray],
        lanes: list[np.ndarray],
        lane_on_route: list[np.ndarray],
        red_polygons: list[list[tuple[shapely.Geometry, np.ndarray]]],
        centerlines: list[G.Polyline | None],
    ) -> SceneBatch:
        """Per-scene map values (lists of S) padded around the tracks of all S scenes."""
        width_d = max((len(d) for d in drivable), default=0)
        width_m = max((len(m) for m in lanes), default=0)
        return cls(
            **tracks.track_arrays(),
            track_scene=tracks.track_scene,
            num_scenes=len(drivable),
            drivable=PolygonSet.of(drivable),
            drivable_kinds=_padded([np.asarray(k, np.int64) for k in drivable_kinds], width_d, -1),
            lanes=PolygonSet.of(lanes),
            lane_on_route=_padded([np.asarray(r, bool) for r in lane_on_route], width_m, False),
            red_polygons=red_polygons,
            centerlines=centerlines,
        )

    def scenes_by_centerline(self) -> list[tuple[G.Polyline, np.ndarray]]:
        """(centreline, (k,) scene indices) for each distinct centreline object: the scenes of a
        log mostly share one (geometry_ops.shared_polyline)."""
        groups: dict[int, list[int]] = {}
        for s, line in enumerate(self.centerlines):
            groups.setdefault(id(line), []).append(s)
        return [(self.centerlines[s[0]], np.asarray(s)) for s in groups.values()]
