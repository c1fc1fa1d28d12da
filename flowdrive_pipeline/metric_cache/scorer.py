"""The EPDMS sub-metrics on simulated ego states, vectorised over proposals and time.

navsim v2.2 `pdm_planner/scoring/pdm_scorer.py` (reference navsim_v2_metrics.md §1.3, §8).
navsim iterates per time step and per intersecting track with shapely queries; here every
(proposal, step, track) pair is tested at once (oriented-box separating axes), and the
per-proposal "ignore list" loops become "the first event per (proposal, track) decides": after
a non-at-fault event navsim ignores the track, and after an at-fault event every later event
gives the same penalty.

Every function scores a batch of S scenes at once (`SceneBatch`; one scene is a batch of one):
proposals are (S * B,) rows, scene-major, B per scene, and every (proposal, track) or (point,
polygon) pair is formed within a scene only. Each pair's answer is the same arithmetic as when
the scene is scored alone, so batching changes no bit of any result.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely

from flowdrive_pipeline.geometry import PACIFICA
from flowdrive_pipeline.metric_cache.cache import INTERSECTION, MetricCache
from flowdrive_pipeline.metric_cache.scene_prep import (
    PolygonSet,
    SceneBatch,
    ScenePrep,
)
from flowdrive_pipeline.pdm import geometry_ops as G
from flowdrive_pipeline.pdm.comfort import history_comfort_scenes
from flowdrive_pipeline.pdm.simulation import HEADING, VEL_X, VEL_Y
from flowdrive_pipeline.pdm.submetrics import MULTIPLIERS

STOPPED_EGO_SPEED = 5e-2  # get_collision_type stopped_speed_threshold
TTC_STOPPED_SPEED = 5e-3  # PDMScorerConfig.stopped_speed_threshold
TTC_OFFSETS = np.arange(0, 10, 3)  # future_time_idcs: 0, 0.3, 0.6, 0.9 s
DDC_HORIZON = 10  # int(1.0 s / 0.1 s)
DDC_COMPLY, DDC_VIOLATE = 2.0, 6.0
LK_LIMIT, LK_STEPS = 0.5, 20  # 0.5 m for ceil(2.0 s / 0.1 s) steps
AHEAD_ANGLE, BEHIND_ANGLE = np.deg2rad(30.0), np.deg2rad(150.0)


@dataclass
class EgoAreas:
    multiple_lanes: np.ndarray  # (B, T)
    non_drivable: np.ndarray  # (B, T)
    oncoming: np.ndarray  # (B, T) centre in no on-route lane / connector
    center_in_intersection: np.ndarray  # (B, T)
    rear_axle_in_intersection: np.ndarray  # (B, T)


def _near_polygons(polygons: PolygonSet, points: np.ndarray) -> np.ndarray:
    """(S, G') indices of each scene's polygons whose bounds meet the bounds of all its points
    (S, P, 2) (the rest hold none of them), -1 as padding."""
    x0, y0, x1, y1 = np.moveaxis(polygons.bounds, -1, 0)  # (S, G) each
    lo, hi = points.min(1), points.max(1)  # (S, 2)
    meets = (
        (x0 <= hi[:, None, 0])
        & (x1 >= lo[:, None, 0])
        & (y0 <= hi[:, None, 1])
        & (y1 >= lo[:, None, 1])
    )
    count = meets.sum(1)
    width = int(count.max()) if count.size else 0
    first = np.argsort(~meets, axis=1, kind="stable")[:, :width]  # the meeting ones, in order
    return np.where(np.arange(width) < count[:, None], first, -1)


def _take(values: np.ndarray, index: np.ndarray, fill: object) -> np.ndarray:
    """values (S, G)[s, index (S, G')] per scene, `fill` where index is -1."""
    if values.shape[1] == 0:
        return np.full(index.shape, fill, dtype=values.dtype)
    taken = np.take_along_axis(values, np.maximum(index, 0), axis=1)
    return np.where(index >= 0, taken, fill)


def _inside(polygons: PolygonSet, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(S, G', P) shapely `contains_xy` of each scene's points (S, P, 2) in its polygons near
    them (boundary outside), in one vectorised call on the pairs whose bounds meet; and the
    (S, G') polygon indices (-1 as padding, never inside)."""
    near = _near_polygons(polygons, points)  # (S, G')
    inside = np.zeros(near.shape + points.shape[1:2], bool)
    if not inside.size:
        return inside, near
    bounds = np.where(
        (near >= 0)[..., None],
        np.take_along_axis(polygons.bounds, np.maximum(near, 0)[..., None], axis=1),
        np.nan,
    )  # (S, G', 4)
    x0, y0, x1, y1 = np.moveaxis(bounds, -1, 0)[..., None]  # (S, G', 1) each
    x, y = points[:, None, :, 0], points[:, None, :, 1]  # (S, 1, P)
    s, g, p = np.nonzero((x >= x0) & (x <= x1) & (y >= y0) & (y <= y1))
    inside[s, g, p] = shapely.contains_xy(
        polygons.polygons[s, near[s, g]], points[s, p, 0], points[s, p, 1]
    )
    return inside, near


def ego_areas(coords: np.ndarray, rear_axle: np.ndarray, batch: SceneBatch) -> EgoAreas:
    """pdm_scorer.py::_calculate_ego_area on (S * B, T, 5, 2) coordinates (+ the rear axle, for
    TTC's intersection test). Every (polygon, point) pair of a scene is one `contains_xy` call;
    per-corner flags are combined column by column (reductions over a length-4 axis are slow)."""
    shape, num_s = coords.shape[:2], batch.num_scenes
    steps = shape[0] // num_s * shape[1]  # B * T per scene
    points = np.concatenate([coords, rear_axle[:, :, None]], 2).reshape(num_s, -1, 2)
    inside, near = _inside(batch.drivable, points)
    inside = inside.reshape(num_s, near.shape[1], steps, 6)  # (S, D', B*T, 6)
    crossing = _take(batch.drivable_kinds, near, -1) == INTERSECTION  # (S, D')
    covered = inside[..., :4].any(1)  # (S, B*T, 4): corners count in every drivable kind
    in_intersection = (inside[..., 4:] & crossing[..., None, None]).any(1)  # (S, B*T, 2)
    lane_points = coords.reshape(num_s, -1, 2)  # corners + centre
    inside, near = _inside(batch.lanes, lane_points)
    inside = inside.reshape(num_s, near.shape[1], steps, 5)  # (S, M', B*T, 5)
    c0, c1, c2, c3 = inside[..., 0], inside[..., 1], inside[..., 2], inside[..., 3]
    lanes_touched = (c0 | c1 | c2 | c3).sum(1)  # (S, B*T)
    single_lane = (c0 & c1 & c2 & c3).any(1)
    on_route = _take(batch.lane_on_route, near, False)  # (S, M')
    center_on_route = (inside[..., 4] & on_route[..., None]).any(1)
    all_covered = covered[..., 0] & covered[..., 1] & covered[..., 2] & covered[..., 3]
    return EgoAreas(
        multiple_lanes=((lanes_touched > 1) & ~single_lane).reshape(shape),
        non_drivable=~all_covered.reshape(shape),
        oncoming=~center_on_route.reshape(shape),
        center_in_intersection=in_intersection[..., 0].reshape(shape),
        rear_axle_in_intersection=in_intersection[..., 1].reshape(shape),
    )


def _candidate_pairs(
    centers: np.ndarray, radius: float, batch: SceneBatch, time_idx: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(S * B, Q, 2) ego centres at observation steps time_idx (Q,) -> (b, q, n) index triples
    of ego/track pairs of the same scene whose bounding circles overlap. Tracks outside the
    envelope of all their scene's proposals at a step are dropped first."""
    per_scene = centers.reshape(batch.num_scenes, -1, *centers.shape[1:])  # (S, B, Q, 2)
    owner = batch.track_scene  # (N,)
    agent_c = batch.centers[time_idx]  # (Q, N, 2)
    reach = radius + batch.radius  # (N,)
    lo = per_scene.min(1)[owner].transpose(1, 0, 2)  # (Q, N, 2): the track's scene's envelope
    hi = per_scene.max(1)[owner].transpose(1, 0, 2)
    near = batch.present[time_idx] & (
        (agent_c >= lo - reach[None, :, None]) & (agent_c <= hi + reach[None, :, None])
    ).all(-1)  # (Q, N)
    q_idx, n_idx = np.nonzero(near)
    if len(q_idx) == 0:
        empty = np.zeros(0, np.int64)
        return empty, empty, empty
    scene = owner[n_idx]
    d = per_scene[scene, :, q_idx] - agent_c[q_idx, n_idx][:, None]  # (K, B, 2)
    k, j = np.nonzero(d[..., 0] ** 2 + d[..., 1] ** 2 <= (reach[n_idx] ** 2)[:, None])
    return scene[k] * per_scene.shape[1] + j, q_idx[k], n_idx[k]


def _overlapping_boxes(
    ego: np.ndarray, n: np.ndarray, t: np.ndarray, batch: SceneBatch
) -> np.ndarray:
    """Exact overlap of ego boxes ego (K, 4, 2) with tracks n at steps t: axis-aligned bounds
    first (a cheap necessary condition), then separating axes on the survivors."""
    track = batch.corners[t, n]  # (K, 4, 2)
    # inscribed circles overlapping is sufficient, bounding boxes overlapping is necessary
    gap = (ego[:, 0] + ego[:, 2]) / 2.0 - batch.centers[t, n]
    inner = gap[:, 0] ** 2 + gap[:, 1] ** 2 <= (PACIFICA.width / 2.0 + batch.inner_radius[n]) ** 2
    hit = inner.copy()
    keep = np.flatnonzero(~inner & G.aabb_overlap(ego, track))
    hit[keep] = G.boxes_intersect(ego[keep], track[keep])
    return hit


def collisions(
    coords: np.ndarray, batch: SceneBatch
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(b, t, n) of every ego-box / track-box overlap at the same step (coords (S * B, T, 5, 2))."""
    radius = G.bounding_radius(PACIFICA.length, PACIFICA.width)
    b, t, n = _candidate_pairs(coords[:, :, 4], radius, batch, np.arange(coords.shape[1]))
    hit = _overlapping_boxes(coords[b, t, :4], n, t, batch)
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
    batch: SceneBatch,
    hits: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> np.ndarray:
    """_calculate_no_at_fault_collision + get_collision_type -> (B,) in {0, 0.5, 1}."""
    num_b = states.shape[0]
    b, t, n = hits
    score = np.ones(num_b)
    if len(b) == 0:
        return score
    first = _first_per_track(b, n, t, batch.corners.shape[1])
    b, t, n = b[first], t[first], n[first]
    st = states[b, t]
    ego_stopped = np.hypot(st[:, VEL_X], st[:, VEL_Y]) <= STOPPED_EGO_SPEED
    track_centroid = batch.centers[t, n]
    behind = _relative_angle(st, track_centroid) > BEHIND_ANGLE
    bumper = coords[b, t][:, [FRONT_LEFT_IDX, FRONT_RIGHT_IDX]]
    front = G.segments_intersect_boxes(bumper, batch.corners[t, n])
    stopped_track = batch.stopped[n]
    lateral_fault = areas.multiple_lanes[b, t] | areas.non_drivable[b, t]
    # type order: STOPPED_EGO, STOPPED_TRACK, ACTIVE_REAR, ACTIVE_FRONT, ACTIVE_LATERAL
    at_fault = ~ego_stopped & (stopped_track | (~behind & (front | lateral_fault)))
    penalty = np.where(batch.is_agent[n], 0.0, 0.5)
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


def traffic_light_compliance(coords: np.ndarray, batch: SceneBatch) -> np.ndarray:
    """_calculate_traffic_light_compliance: ego polygon meets a red on-route connector -> 0."""
    ok = np.ones(coords.shape[0])
    per_scene = coords.shape[0] // batch.num_scenes
    for s, reds in enumerate(batch.red_polygons):
        if reds:  # few scenes have a red light: the others are not looked at
            rows = slice(s * per_scene, (s + 1) * per_scene)
            ok[rows] = _red_light_compliance(coords[rows], reds)
    return ok


def _red_light_compliance(
    coords: np.ndarray, reds: list[tuple[shapely.Geometry, np.ndarray]]
) -> np.ndarray:
    """TLC of one scene's (B, T, 5, 2) coordinates against its (polygon, (T,) red) lights."""
    ok = np.ones(coords.shape[0])
    for polygon, red in reds:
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


def _scene_rows(scenes: np.ndarray, per_scene: int) -> np.ndarray:
    """(k * B,) proposal rows of scenes (k,), scene-major."""
    return (scenes[:, None] * per_scene + np.arange(per_scene)).reshape(-1)


def raw_progress(coords: np.ndarray, batch: SceneBatch) -> np.ndarray:
    """_calculate_progress: centreline projection of the last minus the first centre, >= 0.
    The scenes sharing a centreline are projected in one call, with the method a scene's
    2 * B points alone would get (Polyline.project_batched)."""
    per_scene = coords.shape[0] // batch.num_scenes
    progress = np.zeros(coords.shape[0])
    for line, scenes in batch.scenes_by_centerline():
        rows = _scene_rows(scenes, per_scene)
        ends = np.stack([coords[rows, 0, 4], coords[rows, -1, 4]])  # (2, k * B, 2)
        ends = ends.reshape(2, len(scenes), per_scene, 2).transpose(1, 0, 2, 3)  # (k, 2, B, 2)
        measure = line.project_batched(ends.reshape(-1, 2), 2 * per_scene)
        start, end = measure.reshape(len(scenes), 2, per_scene).transpose(1, 0, 2)  # (k, B) each
        progress[rows] = np.maximum(end - start, 0.0).reshape(-1)
    return progress


def time_to_collision(
    states: np.ndarray,
    coords: np.ndarray,
    areas: EgoAreas,
    batch: SceneBatch,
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
    b, col, n = _candidate_pairs(centers, radius, batch, time_idx)
    k, s = col // len(steps) + 1, col % len(steps)
    keep = speed[b, s] >= TTC_STOPPED_SPEED
    b, s, n, k = b[keep], s[keep], n[keep], k[keep]
    boxes = coords[b, s, :4] + shift.reshape(num_b, -1, 2)[b, (k - 1) * len(steps) + s][:, None]
    hit = _overlapping_boxes(boxes, n, s + TTC_OFFSETS[k], batch)
    events.append((b[hit], s[hit], n[hit], k[hit]))
    b, s, n, k = (np.concatenate(x) for x in zip(*events, strict=True))
    score = np.ones(num_b)
    if len(b) == 0:
        return score
    first = _first_per_track(b, n, s * len(TTC_OFFSETS) + k, batch.corners.shape[1])
    b, s, n, k = b[first], s[first], n[first], k[first]
    angle = _relative_angle(states[b, s], batch.centers[s + TTC_OFFSETS[k], n])
    risky_area = (
        areas.multiple_lanes[b, s]
        | areas.non_drivable[b, s]
        | areas.rear_axle_in_intersection[b, s]
    )
    violation = (angle < AHEAD_ANGLE) | (risky_area & (angle <= BEHIND_ANGLE))
    score[b[violation]] = 0.0
    return score


def lane_keeping(coords: np.ndarray, areas: EgoAreas, batch: SceneBatch) -> np.ndarray:
    """_calculate_lane_keeping: > 0.5 m from the centreline for 20 consecutive non-intersection
    steps -> 0 (intersection steps neither count nor reset). The scenes sharing a centreline
    are tested in one call, with the method a scene's B * T points alone would get."""
    shape = coords.shape[:2]
    per_scene = shape[0] // batch.num_scenes
    exceed = np.zeros(shape, bool)
    for line, scenes in batch.scenes_by_centerline():
        rows = _scene_rows(scenes, per_scene)
        centres = coords[rows, :, 4].reshape(-1, 2)  # (k * B * T, 2)
        far = line.distance_exceeds(centres, LK_LIMIT, call_size=per_scene * shape[1])
        exceed[rows] = far.reshape(len(rows), shape[1])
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


def score_batch(
    states: np.ndarray,
    batch: SceneBatch,
    pasts: list[np.ndarray | None],
    comfort_rows: slice | None = None,
) -> SubScores:
    """All sub-metrics (S * B,) of (S * B, 41, 11) simulated states: B proposals of each of the
    batch's S scenes, scene-major; `pasts`: each scene's logged past (None: HC 1).

    `comfort_rows`: the rows of each scene whose HC is needed (the others get 1 without the
    Savitzky-Golay work; the evaluation needs the agents' only)."""
    coords = G.ego_coords(states)  # (S * B, T, 5, 2)
    areas = ego_areas(coords, states[..., :2], batch)
    hits = collisions(coords, batch)
    return SubScores(
        nc=no_at_fault_collision(states, coords, areas, batch, hits),
        dac=np.where(areas.non_drivable.any(-1), 0.0, 1.0),
        ddc=driving_direction_compliance(coords, areas),
        tlc=traffic_light_compliance(coords, batch),
        progress=raw_progress(coords, batch),
        ttc=time_to_collision(states, coords, areas, batch, hits),
        lk=lane_keeping(coords, areas, batch),
        hc=_history_comfort_rows(states, pasts, comfort_rows),
    )


def score_states(
    states: np.ndarray,
    cache: MetricCache,
    prep: ScenePrep,
    past: np.ndarray | None = None,
    comfort_rows: slice | None = None,
) -> SubScores:
    """All sub-metrics of one scene's (B, 41, 11) simulated states (PDMScorer.score_proposals);
    `comfort_rows` as in score_batch."""
    return score_batch(states, SceneBatch.of([prep]), [past], comfort_rows)


def _history_comfort_rows(
    states: np.ndarray, pasts: list[np.ndarray | None], rows: slice | None
) -> np.ndarray:
    """(S * B,) HC: rows `rows` of each scene scored against its own past, the others 1."""
    per_scene = states.shape[0] // len(pasts)
    hc = np.ones((len(pasts), per_scene))
    scenes = states.reshape(len(pasts), per_scene, *states.shape[1:])  # (S, B, T, 11)
    rows = slice(None) if rows is None else rows
    hc[:, rows] = history_comfort_scenes(scenes[:, rows], pasts)
    return hc.reshape(-1)
