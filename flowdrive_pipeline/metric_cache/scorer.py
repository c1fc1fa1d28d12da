"""The EPDMS sub-metrics on simulated ego states, vectorised over proposals and time.

navsim v2.2 `pdm_planner/scoring/pdm_scorer.py` (reference navsim_v2_metrics.md §1.3, §8).
navsim iterates per time step and per intersecting track with shapely queries; here every
(proposal, step, track) pair is tested at once (oriented-box separating axes), and the
per-proposal "ignore list" loops become "the first event per (proposal, track) decides": after
a non-at-fault event navsim ignores the track, and after an at-fault event every later event
gives the same penalty.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely

from flowdrive_pipeline.geometry import PACIFICA
from flowdrive_pipeline.metric_cache.cache import INTERSECTION, NUM_AGENT_TYPES, MetricCache
from flowdrive_pipeline.pdm import geometry_ops as G
from flowdrive_pipeline.pdm.comfort import history_comfort
from flowdrive_pipeline.pdm.simulation import HEADING, VEL_X, VEL_Y
from flowdrive_pipeline.pdm.submetrics import MULTIPLIERS

STOPPED_EGO_SPEED = 5e-2  # get_collision_type stopped_speed_threshold
STOPPED_TRACK_SPEED = 5e-2  # nuplan is_track_stopped
TTC_STOPPED_SPEED = 5e-3  # PDMScorerConfig.stopped_speed_threshold
TTC_OFFSETS = np.arange(0, 10, 3)  # future_time_idcs: 0, 0.3, 0.6, 0.9 s
DDC_HORIZON = 10  # int(1.0 s / 0.1 s)
DDC_COMPLY, DDC_VIOLATE = 2.0, 6.0
LK_LIMIT, LK_STEPS = 0.5, 20  # 0.5 m for ceil(2.0 s / 0.1 s) steps
AHEAD_ANGLE, BEHIND_ANGLE = np.deg2rad(30.0), np.deg2rad(150.0)


@dataclass
class ScenePrep:
    """Proposal-independent arrays of one MetricCache, built once per scene."""

    corners: np.ndarray  # (T, N, 4, 2) agent corners, NaN where absent
    centers: np.ndarray  # (T, N, 2)
    present: np.ndarray  # (T, N) bool (less the log-replay t = 0 overlaps, if log_replay)
    radius: np.ndarray  # (N,) half diagonal
    inner_radius: np.ndarray  # (N,) half of the shorter side
    is_agent: np.ndarray  # (N,) bool: VEHICLE, PEDESTRIAN, BICYCLE, EGO
    stopped: np.ndarray  # (N,) bool: nuplan is_track_stopped on the first frame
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
        boxes = cache.agent_boxes  # (T, N, 5)
        present = ~np.isnan(boxes[..., 0])
        corners = G.agent_corners(np.nan_to_num(boxes))
        corners[~present] = np.nan
        if log_replay:
            removed = _overlapping_at_start(cache, corners[0], present[0])
            present = present & ~removed[None]
        for polys in (cache.lane_polygons, cache.drivable_polygons, cache.light_polygons):
            G.prepare_all(polys)
        red = [
            (cache.light_polygons[i], cache.red_light_mask[:, i])
            for i in range(len(cache.light_polygons))
            if cache.red_light_mask[:, i].any()
        ]
        return cls(
            corners=corners,
            centers=boxes[..., :2],
            present=present,
            # sizes from any step: a track need not exist at t = 0
            radius=G.bounding_radius(np.nanmax(boxes[:, :, 3], 0), np.nanmax(boxes[:, :, 4], 0))
            if boxes.shape[1]
            else np.zeros(0),
            inner_radius=np.nanmin(boxes[:, :, 3:5], axis=(0, 2)) / 2.0
            if boxes.shape[1]
            else np.zeros(0),
            is_agent=cache.agent_types < NUM_AGENT_TYPES,
            stopped=(cache.agent_types >= NUM_AGENT_TYPES)
            | (cache.agent_speed <= STOPPED_TRACK_SPEED),
            intersections=cache.drivable_polygons[cache.drivable_kinds == INTERSECTION],
            route_lanes=cache.on_route_lane_polygons,
            lane_polygons=cache.lane_polygons,
            drivable=cache.drivable_polygons,
            drivable_kinds=cache.drivable_kinds,
            lane_on_route=np.isin(cache.lane_ids, cache.route_lane_ids),
            red_polygons=red,
            centerline=G.shared_polyline(cache.centerline),
        )


def _overlapping_at_start(
    cache: MetricCache, corners0: np.ndarray, present0: np.ndarray
) -> np.ndarray:
    """log_replay_traffic_agents.py: tracks intersecting the ego box at t = 0 are removed."""
    state = np.zeros(11)
    state[:3] = cache.ego_state[:3]
    ego = G.ego_coords(state)[None, :4]  # (1, 4, 2)
    hit = np.zeros(len(present0), bool)
    idx = np.flatnonzero(present0)
    hit[idx] = G.boxes_intersect(np.repeat(ego, len(idx), 0), corners0[idx])
    return hit


@dataclass
class EgoAreas:
    multiple_lanes: np.ndarray  # (B, T)
    non_drivable: np.ndarray  # (B, T)
    oncoming: np.ndarray  # (B, T) centre in no on-route lane / connector
    center_in_intersection: np.ndarray  # (B, T)
    rear_axle_in_intersection: np.ndarray  # (B, T)


def _overlapping(polygons: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Indices of polygons whose bounds meet the bounds of all points (the rest hold none)."""
    if len(polygons) == 0:
        return np.zeros(0, np.int64)
    bounds = shapely.bounds(polygons)  # (G, 4)
    lo, hi = points.min(0), points.max(0)
    return np.flatnonzero(
        (bounds[:, 0] <= hi[0])
        & (bounds[:, 2] >= lo[0])
        & (bounds[:, 1] <= hi[1])
        & (bounds[:, 3] >= lo[1])
    )


def _inside(polygons: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(G, P) shapely `contains_xy` of every polygon and point (boundary outside), in one
    vectorised call on the pairs whose bounds meet (the others hold nothing)."""
    inside = np.zeros((len(polygons), len(points)), bool)
    if not inside.size:
        return inside
    x0, y0, x1, y1 = shapely.bounds(polygons).T[..., None]  # (G, 1) each
    x, y = points[:, 0], points[:, 1]
    g, p = np.nonzero((x >= x0) & (x <= x1) & (y >= y0) & (y <= y1))
    inside[g, p] = shapely.contains_xy(polygons[g], x[p], y[p])
    return inside


def ego_areas(coords: np.ndarray, rear_axle: np.ndarray, prep: ScenePrep) -> EgoAreas:
    """pdm_scorer.py::_calculate_ego_area on (B, T, 5, 2) coordinates (+ the rear axle, for
    TTC's intersection test). Every (polygon, point) pair is one `contains_xy` call; per-corner
    flags are combined column by column (reductions over a length-4 axis are slow)."""
    shape = coords.shape[:2]
    points = np.concatenate([coords, rear_axle[:, :, None]], 2).reshape(-1, 2)  # (B*T*6, 2)
    near = _overlapping(prep.drivable, points)
    inside = _inside(prep.drivable[near], points).reshape(len(near), -1, 6)  # (D', B*T, 6)
    crossing = prep.drivable_kinds[near] == INTERSECTION  # corners, centre and rear axle
    covered = inside[:, :, :4].any(0)  # (B*T, 4): corners count in every drivable kind
    in_intersection = inside[crossing][:, :, 4:].any(0)  # (B*T, 2): centre, rear axle
    lane_points = coords.reshape(-1, 2)  # corners + centre
    near = _overlapping(prep.lane_polygons, lane_points)
    inside = _inside(prep.lane_polygons[near], lane_points).reshape(len(near), -1, 5)
    c0, c1, c2, c3 = inside[..., 0], inside[..., 1], inside[..., 2], inside[..., 3]  # (M', B*T)
    lanes_touched = (c0 | c1 | c2 | c3).sum(0)
    single_lane = (c0 & c1 & c2 & c3).any(0)
    center_on_route = inside[prep.lane_on_route[near], :, 4].any(0)
    all_covered = covered[:, 0] & covered[:, 1] & covered[:, 2] & covered[:, 3]
    return EgoAreas(
        multiple_lanes=((lanes_touched > 1) & ~single_lane).reshape(shape),
        non_drivable=~all_covered.reshape(shape),
        oncoming=~center_on_route.reshape(shape),
        center_in_intersection=in_intersection[:, 0].reshape(shape),
        rear_axle_in_intersection=in_intersection[:, 1].reshape(shape),
    )


def _candidate_pairs(
    centers: np.ndarray, radius: float, prep: ScenePrep, time_idx: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(B, S, 2) ego centres at observation steps time_idx (S,) -> (b, s, n) index triples of
    ego/track pairs whose bounding circles overlap. Tracks outside the envelope of all
    proposals at a step are dropped first."""
    agent_c = prep.centers[time_idx]  # (S, N, 2)
    reach = radius + prep.radius  # (N,)
    lo, hi = centers.min(0), centers.max(0)  # (S, 2)
    near = prep.present[time_idx] & (
        (agent_c >= lo[:, None] - reach[None, :, None])
        & (agent_c <= hi[:, None] + reach[None, :, None])
    ).all(-1)  # (S, N)
    s_idx, n_idx = np.nonzero(near)
    if len(s_idx) == 0:
        empty = np.zeros(0, np.int64)
        return empty, empty, empty
    d = centers[:, s_idx] - agent_c[s_idx, n_idx]  # (B, Q, 2)
    b, q = np.nonzero(d[..., 0] ** 2 + d[..., 1] ** 2 <= reach[n_idx] ** 2)
    return b, s_idx[q], n_idx[q]


def _overlapping_boxes(
    ego: np.ndarray, b: np.ndarray, s: np.ndarray, n: np.ndarray, t: np.ndarray, prep: ScenePrep
) -> np.ndarray:
    """Exact overlap of ego boxes ego (K, 4, 2) with tracks n at steps t: axis-aligned bounds
    first (a cheap necessary condition), then separating axes on the survivors."""
    track = prep.corners[t, n]  # (K, 4, 2)
    # inscribed circles overlapping is sufficient, bounding boxes overlapping is necessary
    gap = (ego[:, 0] + ego[:, 2]) / 2.0 - prep.centers[t, n]
    inner = gap[:, 0] ** 2 + gap[:, 1] ** 2 <= (PACIFICA.width / 2.0 + prep.inner_radius[n]) ** 2
    hit = inner.copy()
    keep = np.flatnonzero(~inner & G.aabb_overlap(ego, track))
    hit[keep] = G.boxes_intersect(ego[keep], track[keep])
    return hit


def collisions(coords: np.ndarray, prep: ScenePrep) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(b, t, n) of every ego-box / track-box overlap at the same step."""
    radius = G.bounding_radius(PACIFICA.length, PACIFICA.width)
    b, t, n = _candidate_pairs(coords[:, :, 4], radius, prep, np.arange(coords.shape[1]))
    hit = _overlapping_boxes(coords[b, t, :4], b, t, n, t, prep)
    return b[hit], t[hit], n[hit]


def _first_per_track(
    b: np.ndarray, n: np.ndarray, order: np.ndarray, num_tracks: int
) -> np.ndarray:
    """Indices of the earliest event (by `order`) of every (proposal, track) pair."""
    key = b.astype(np.int64) * max(num_tracks, 1) + n
    sort = np.lexsort((order, key))
    first = np.ones(len(sort), bool)
    first[1:] = key[sort][1:] != key[sort][:-1]
    return sort[first]


def no_at_fault_collision(
    states: np.ndarray,
    coords: np.ndarray,
    areas: EgoAreas,
    prep: ScenePrep,
    hits: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> np.ndarray:
    """_calculate_no_at_fault_collision + get_collision_type -> (B,) in {0, 0.5, 1}."""
    num_b = states.shape[0]
    b, t, n = hits
    score = np.ones(num_b)
    if len(b) == 0:
        return score
    first = _first_per_track(b, n, t, prep.corners.shape[1])
    b, t, n = b[first], t[first], n[first]
    st = states[b, t]
    ego_stopped = np.hypot(st[:, VEL_X], st[:, VEL_Y]) <= STOPPED_EGO_SPEED
    track_centroid = prep.centers[t, n]
    behind = _relative_angle(st, track_centroid) > BEHIND_ANGLE
    bumper = coords[b, t][:, [FRONT_LEFT_IDX, FRONT_RIGHT_IDX]]
    front = G.segments_intersect_boxes(bumper, prep.corners[t, n])
    stopped_track = prep.stopped[n]
    lateral_fault = areas.multiple_lanes[b, t] | areas.non_drivable[b, t]
    # type order: STOPPED_EGO, STOPPED_TRACK, ACTIVE_REAR, ACTIVE_FRONT, ACTIVE_LATERAL
    at_fault = ~ego_stopped & (stopped_track | (~behind & (front | lateral_fault)))
    penalty = np.where(prep.is_agent[n], 0.0, 0.5)
    np.minimum.at(score, b[at_fault], penalty[at_fault])
    return score


FRONT_LEFT_IDX, FRONT_RIGHT_IDX = G.FRONT_LEFT, G.FRONT_RIGHT


def _relative_angle(states: np.ndarray, points: np.ndarray) -> np.ndarray:
    """nuplan idm/utils.py::get_agent_relative_angle from the rear axle (K, 11) to points (K, 2)."""
    vec = points - states[:, :2]
    norm = np.maximum(np.linalg.norm(vec, axis=-1), 1e-12)
    heading = np.stack([np.cos(states[:, HEADING]), np.sin(states[:, HEADING])], -1)
    return np.arccos(np.clip((vec * heading).sum(-1) / norm, -1.0, 1.0))


def driving_direction_compliance(coords: np.ndarray, areas: EgoAreas) -> np.ndarray:
    """_calculate_driving_direction_compliance: max 1 s windowed oncoming progress -> (B,)."""
    center = coords[:, :, 4]
    progress = np.zeros(center.shape[:2])
    progress[:, 1:] = np.linalg.norm(np.diff(center, axis=1), axis=-1)
    progress[~areas.oncoming | areas.center_in_intersection] = 0.0
    csum = np.pad(np.cumsum(progress, axis=1), ((0, 0), (1, 0)))  # (B, T+1)
    idx = np.arange(progress.shape[1])
    window = csum[:, idx + 1] - csum[:, np.maximum(0, idx - DDC_HORIZON)]  # sum over [t-10, t]
    worst = window.max(-1)
    return np.where(worst < DDC_COMPLY, 1.0, np.where(worst < DDC_VIOLATE, 0.5, 0.0))


def traffic_light_compliance(coords: np.ndarray, prep: ScenePrep) -> np.ndarray:
    """_calculate_traffic_light_compliance: ego polygon meets a red on-route connector -> 0."""
    num_b = coords.shape[0]
    ok = np.ones(num_b)
    for polygon, red in prep.red_polygons:
        x0, y0, x1, y1 = shapely.bounds(polygon)
        c = coords[:, :, :4]
        near = (
            (c[..., 0].max(-1) >= x0)
            & (c[..., 0].min(-1) <= x1)
            & (c[..., 1].max(-1) >= y0)
            & (c[..., 1].min(-1) <= y1)
            & red[None]
        )
        b, t = np.nonzero(near & (ok[:, None] > 0))
        if len(b) == 0:
            continue
        ring = np.concatenate([c[b, t], c[b, t, :1]], 1)  # (K, 5, 2)
        hit = shapely.intersects(shapely.polygons(ring), polygon)
        ok[b[hit]] = 0.0
    return ok


def raw_progress(coords: np.ndarray, centerline: G.Polyline) -> np.ndarray:
    """_calculate_progress: centreline projection of the last minus the first centre, >= 0."""
    start, end = np.split(
        centerline.project(np.concatenate([coords[:, 0, 4], coords[:, -1, 4]])), 2
    )
    return np.maximum(end - start, 0.0)


def time_to_collision(
    states: np.ndarray,
    coords: np.ndarray,
    areas: EgoAreas,
    prep: ScenePrep,
    hits: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> np.ndarray:
    """_calculate_ttc: the ego box shifted along its heading at its speed by 0/0.3/0.6/0.9 s,
    at steps 0..31, against tracks at the shifted step -> (B,) in {0, 1}."""
    num_b, num_t = states.shape[:2]
    steps = np.arange(num_t - TTC_OFFSETS.max())  # 0..31
    speed = np.hypot(states[..., VEL_X], states[..., VEL_Y])  # (B, T)
    direction = (
        np.stack([np.cos(states[..., HEADING]), np.sin(states[..., HEADING])], -1)
        * speed[..., None]
    )
    radius = G.bounding_radius(PACIFICA.length, PACIFICA.width)
    b0, t0, n0 = hits  # offset 0 is the unshifted box: NC's overlaps at steps 0..31
    keep = (t0 <= steps[-1]) & (speed[b0, t0] >= TTC_STOPPED_SPEED)
    events = [(b0[keep], t0[keep], n0[keep], np.zeros(keep.sum(), np.int64))]
    # the shifted offsets at once, as columns (offset k - 1) * S + s: only the first event per
    # (proposal, track) counts, so testing all of them gives the same first events
    shifted = TTC_OFFSETS[1:]  # (O,)
    shift = direction[:, steps][:, None] * (shifted[:, None, None] * 0.1)  # (B, O, S, 2)
    centers = (coords[:, steps, 4][:, None] + shift).reshape(num_b, -1, 2)  # (B, O*S, 2)
    time_idx = (steps[None] + shifted[:, None]).reshape(-1)  # (O*S,)
    b, col, n = _candidate_pairs(centers, radius, prep, time_idx)
    k, s = col // len(steps) + 1, col % len(steps)
    keep = speed[b, s] >= TTC_STOPPED_SPEED
    b, s, n, k = b[keep], s[keep], n[keep], k[keep]
    boxes = coords[b, s, :4] + shift.reshape(num_b, -1, 2)[b, (k - 1) * len(steps) + s][:, None]
    hit = _overlapping_boxes(boxes, b, s, n, s + TTC_OFFSETS[k], prep)
    events.append((b[hit], s[hit], n[hit], k[hit]))
    b, s, n, k = (np.concatenate(x) for x in zip(*events, strict=True))
    score = np.ones(num_b)
    if len(b) == 0:
        return score
    first = _first_per_track(b, n, s * len(TTC_OFFSETS) + k, prep.corners.shape[1])
    b, s, n, k = b[first], s[first], n[first], k[first]
    angle = _relative_angle(states[b, s], prep.centers[s + TTC_OFFSETS[k], n])
    risky_area = (
        areas.multiple_lanes[b, s]
        | areas.non_drivable[b, s]
        | areas.rear_axle_in_intersection[b, s]
    )
    violation = (angle < AHEAD_ANGLE) | (risky_area & (angle <= BEHIND_ANGLE))
    score[b[violation]] = 0.0
    return score


def lane_keeping(coords: np.ndarray, areas: EgoAreas, centerline: G.Polyline) -> np.ndarray:
    """_calculate_lane_keeping: > 0.5 m from the centreline for 20 consecutive non-intersection
    steps -> 0 (intersection steps neither count nor reset)."""
    shape = coords.shape[:2]
    exceed = centerline.distance_exceeds(coords[:, :, 4].reshape(-1, 2), LK_LIMIT).reshape(shape)
    counted = ~areas.center_in_intersection
    position = np.cumsum(counted, axis=1)  # index among counted steps
    # the run at a counted exceeding step = its position - that of the last counted reset
    resets = np.where(counted & ~exceed, position, 0)
    run = position - np.maximum.accumulate(resets, axis=1)
    failed = (counted & exceed & (run >= LK_STEPS)).any(1)
    return np.where(failed, 0.0, 1.0)


@dataclass
class SubScores:
    """Per-proposal sub-metrics before EP normalisation (all (B,))."""

    nc: np.ndarray
    dac: np.ndarray
    ddc: np.ndarray
    tlc: np.ndarray
    progress: np.ndarray  # raw metres
    ttc: np.ndarray
    lk: np.ndarray
    hc: np.ndarray

    @property
    def multiplier(self) -> np.ndarray:
        """The product of the multiplier metrics (submetrics.MULTIPLIERS), the EP weighting."""
        return np.prod([getattr(self, name) for name in MULTIPLIERS], axis=0)


def score_states(
    states: np.ndarray,
    cache: MetricCache,
    prep: ScenePrep,
    past: np.ndarray | None = None,
    comfort_rows: slice | None = None,
) -> SubScores:
    """All sub-metrics of (B, 41, 11) simulated states (PDMScorer.score_proposals).

    `comfort_rows`: the rows whose HC is needed (the others get 1 without the Savitzky-Golay
    work; the evaluation needs the agents' only)."""
    coords = G.ego_coords(states)  # (B, T, 5, 2)
    areas = ego_areas(coords, states[..., :2], prep)
    centerline = prep.centerline
    hits = collisions(coords, prep)
    return SubScores(
        nc=no_at_fault_collision(states, coords, areas, prep, hits),
        dac=np.where(areas.non_drivable.any(-1), 0.0, 1.0),
        ddc=driving_direction_compliance(coords, areas),
        tlc=traffic_light_compliance(coords, prep),
        progress=raw_progress(coords, centerline),
        ttc=time_to_collision(states, coords, areas, prep, hits),
        lk=lane_keeping(coords, areas, centerline),
        hc=_history_comfort_rows(states, past, comfort_rows),
    )


def _history_comfort_rows(
    states: np.ndarray, past: np.ndarray | None, rows: slice | None
) -> np.ndarray:
    if rows is None or past is None:
        return history_comfort(states, past)
    hc = np.ones(states.shape[0])
    hc[rows] = history_comfort(states[rows], past)
    return hc
