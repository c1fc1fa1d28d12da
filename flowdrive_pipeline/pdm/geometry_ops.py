"""Vectorised geometry for scoring: oriented-box overlap (separating axes), point-in-polygon with
bounding-box pruning, and ego footprint coordinates.

Exact replacements for the per-step shapely STRtree queries in navsim's `pdm_scorer.py`: two
convex boxes intersect (shapely `intersects`, touching included) iff no separating axis exists
among their 4 edge normals.
"""

from __future__ import annotations

from collections import OrderedDict
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np
import shapely

from flowdrive_pipeline.geometry import PACIFICA, VehicleParameters

if TYPE_CHECKING:  # scipy is imported where a Polyline is built (light module imports)
    from scipy.spatial import cKDTree

# navsim BBCoordsIndex: FRONT_LEFT, REAR_LEFT, REAR_RIGHT, FRONT_RIGHT, CENTER
FRONT_LEFT, REAR_LEFT, REAR_RIGHT, FRONT_RIGHT, CENTER = range(5)


def ego_coords(states: np.ndarray, vehicle: VehicleParameters = PACIFICA) -> np.ndarray:
    """(..., 11) rear-axle states -> (..., 5, 2) corners FL, RL, RR, FR + centre
    (pdm_array_representation.py::state_array_to_coords_array)."""
    heading = states[..., 2]
    cos, sin = np.cos(heading), np.sin(heading)
    center = states[..., :2] + vehicle.rear_axle_to_center * np.stack([cos, sin], -1)
    half_l, half_w = vehicle.length / 2.0, vehicle.width / 2.0
    lon = np.array([half_l, -half_l, -half_l, half_l, 0.0])
    lat = np.array([half_w, half_w, -half_w, -half_w, 0.0])
    x = center[..., 0, None] + lon * cos[..., None] - lat * sin[..., None]
    y = center[..., 1, None] + lon * sin[..., None] + lat * cos[..., None]
    return np.stack([x, y], -1)


def agent_corners(boxes: np.ndarray) -> np.ndarray:
    """(..., 5) centre x, y, heading, length, width -> (..., 4, 2) corners FL, RL, RR, FR
    (geometry.box_corners with elementwise ops)."""
    cos, sin = np.cos(boxes[..., 2:3]), np.sin(boxes[..., 2:3])
    lon = boxes[..., 3:4] / 2.0 * np.array([1.0, -1.0, -1.0, 1.0])
    lat = boxes[..., 4:5] / 2.0 * np.array([1.0, 1.0, -1.0, -1.0])
    x = boxes[..., 0:1] + lon * cos - lat * sin
    y = boxes[..., 1:2] + lon * sin + lat * cos
    return np.stack([x, y], -1)


def _axes(corners: np.ndarray) -> np.ndarray:
    """(K, 4, 2) box corners -> (K, 2, 2) unit edge directions (the box's two face normals)."""
    axes = np.stack([corners[:, 0] - corners[:, 1], corners[:, 0] - corners[:, 3]], 1)
    norm = np.sqrt(axes[..., 0] ** 2 + axes[..., 1] ** 2)[..., None]
    return axes / np.maximum(norm, 1e-12)


def _extent(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """min, max over the small last axis of (..., P) with elementwise ops (numpy reductions
    over a length-4 axis are several times slower)."""
    lo, hi = p[..., 0], p[..., 0]
    for i in range(1, p.shape[-1]):
        lo, hi = np.minimum(lo, p[..., i]), np.maximum(hi, p[..., i])
    return lo, hi


def _separated(a: np.ndarray, b: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """Any axis (K, A, 2) separating point sets a (K, Pa, 2) and b (K, Pb, 2) -> (K,)."""
    ax, ay = axes[:, :, None, 0], axes[:, :, None, 1]  # (K, A, 1)
    lo_a, hi_a = _extent(a[:, None, :, 0] * ax + a[:, None, :, 1] * ay)  # (K, A)
    lo_b, hi_b = _extent(b[:, None, :, 0] * ax + b[:, None, :, 1] * ay)
    apart = (hi_a < lo_b) | (hi_b < lo_a)  # (K, A)
    out = apart[:, 0]
    for i in range(1, apart.shape[1]):
        out = out | apart[:, i]
    return out


def aabb_overlap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Axis-aligned bounds of (K, P, 2) point sets overlap -> (K,): a necessary condition."""
    lo_ax, hi_ax = _extent(a[..., 0])
    lo_ay, hi_ay = _extent(a[..., 1])
    lo_bx, hi_bx = _extent(b[..., 0])
    lo_by, hi_by = _extent(b[..., 1])
    return (lo_ax <= hi_bx) & (lo_bx <= hi_ax) & (lo_ay <= hi_by) & (lo_by <= hi_ay)


def boxes_intersect(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pairwise overlap of boxes a (K, 4, 2) and b (K, 4, 2), touching included -> (K,)."""
    if len(a) == 0:
        return np.zeros(0, bool)
    axes = np.concatenate([_axes(a), _axes(b)], 1)  # (K, 4, 2)
    return ~_separated(a, b, axes)


def segments_intersect_boxes(seg: np.ndarray, box: np.ndarray) -> np.ndarray:
    """Segments (K, 2, 2) vs boxes (K, 4, 2) -> (K,): axes = box normals + segment normal."""
    if len(seg) == 0:
        return np.zeros(0, bool)
    d = seg[:, 1] - seg[:, 0]
    normal = np.stack([-d[:, 1], d[:, 0]], -1)
    normal = normal / np.maximum(np.linalg.norm(normal, axis=-1, keepdims=True), 1e-12)
    axes = np.concatenate([_axes(box), normal[:, None]], 1)  # (K, 3, 2)
    return ~_separated(seg, box, axes)


def bounding_radius(length: np.ndarray | float, width: np.ndarray | float) -> np.ndarray:
    return 0.5 * np.hypot(length, width)


def points_in_polygon(polygon: shapely.Geometry, xy: np.ndarray) -> np.ndarray:
    """(P, 2) points strictly inside `polygon` (shapely `contains`: boundary is outside) -> (P,)."""
    out = np.zeros(len(xy), bool)
    if len(xy) == 0:
        return out
    x0, y0, x1, y1 = shapely.bounds(polygon)
    cand = np.flatnonzero((xy[:, 0] >= x0) & (xy[:, 0] <= x1) & (xy[:, 1] >= y0) & (xy[:, 1] <= y1))
    if len(cand):
        out[cand] = shapely.contains_xy(polygon, xy[cand, 0], xy[cand, 1])
    return out


def prepare_all(polygons: np.ndarray) -> None:
    """Prepare (in place) every geometry of a (G,) object array; already prepared ones are
    skipped by shapely, and scenes of a metric-cache shard share their map polygons."""
    if len(polygons):
        shapely.prepare(np.asarray(polygons, dtype=object))


def _point_distance(px: np.ndarray, py: np.ndarray, qx: np.ndarray, qy: np.ndarray) -> np.ndarray:
    """GEOS Coordinate::distance: sqrt(dx * dx + dy * dy)."""
    dx, dy = px - qx, py - qy
    return np.sqrt(dx * dx + dy * dy)


def _segment_distance_and_measure(
    p: np.ndarray, a: np.ndarray, b: np.ndarray, length: np.ndarray, start: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Points p (K, 2) against segments a -> b (K, 2) with GEOS's arithmetic, operation for
    operation: (K,) Distance::pointToSegment and (K,) LengthIndexOfPoint::segmentNearestMeasure
    (start measure + LineSegment::projectionFactor x length, the factor clamped to [0, 1])."""
    px, py, ax, ay, bx, by = p[:, 0], p[:, 1], a[:, 0], a[:, 1], b[:, 0], b[:, 1]
    ex, ey = bx - ax, by - ay
    len2 = ex * ex + ey * ey
    with np.errstate(divide="ignore", invalid="ignore"):
        r = ((px - ax) * ex + (py - ay) * ey) / len2  # NaN / inf on a zero-length segment
        s = ((ay - py) * ex - (ax - px) * ey) / len2
    distance = np.where(
        r <= 0.0,
        _point_distance(px, py, ax, ay),
        np.where(r >= 1.0, _point_distance(px, py, bx, by), np.abs(s) * np.sqrt(len2)),
    )
    degenerate = (ax == bx) & (ay == by)
    distance[degenerate] = _point_distance(px, py, ax, ay)[degenerate]
    measure = np.where(r <= 0.0, start, np.where(r <= 1.0, start + r * length, start + length))
    # projectionFactor returns exactly 0 / 1 when p is an end point; r equals those there
    return distance, np.where(degenerate, start, measure)


class LineLocator:
    """shapely.line_locate_point of points on Q LineStrings of the same vertex count (a path
    and its parallels), bit for bit, without GEOS's scan of every segment.

    GEOS (linearref/LengthIndexOfPoint.cpp::indexOfFromStart) returns the measure on the first
    segment at the least distance, measures being running sums of segment lengths. A segment
    within the nearest-vertex distance d of a point has an end within d + (longest segment) / 2
    of it, so only the segments at such vertices are evaluated, with GEOS's formulas; the least
    one and its ties are among them."""

    def __init__(self, lines: np.ndarray) -> None:
        lines = np.asarray(lines, np.float64)
        self.lines = lines[None] if lines.ndim == 2 else lines  # (Q, P, 2)
        a, b = self.lines[:, :-1], self.lines[:, 1:]
        self.length = _point_distance(a[..., 0], a[..., 1], b[..., 0], b[..., 1])  # (Q, P-1)
        running = np.cumsum(self.length, axis=1)  # sequential, as GEOS's measure +=
        self.start = np.concatenate([np.zeros((len(running), 1)), running[:, :-1]], 1)
        self.reach = self.length.max(1) / 2.0 if self.length.size else np.zeros(len(self.lines))

    @cached_property
    def shapes(self) -> np.ndarray | None:
        """(Q,) the LineStrings, for the points this class leaves to shapely."""
        return shapely.linestrings(self.lines) if self.lines.shape[1] > 1 else None

    def locate(self, xy: np.ndarray, line: np.ndarray | int = 0) -> np.ndarray:
        """(K, 2) points, each on line `line` ((K,) indices or one) -> (K,) measures."""
        xy = np.asarray(xy, np.float64).reshape(-1, 2)
        line = np.broadcast_to(np.asarray(line, np.int64), (len(xy),))
        if self.lines.shape[1] < 2 or not len(xy) or not np.isfinite(xy).all():
            return shapely.line_locate_point(
                None if self.shapes is None else self.shapes[line], shapely.points(xy)
            )
        owner, vertex = self._candidate_vertices(xy, line)
        owner, seg = np.concatenate([owner, owner]), np.concatenate([vertex - 1, vertex])
        keep = (seg >= 0) & (seg < self.length.shape[1])
        owner, seg = owner[keep], seg[keep]
        q = line[owner]
        dist, measure = _segment_distance_and_measure(
            xy[owner], self.lines[q, seg], self.lines[q, seg + 1], self.length[q, seg],
            self.start[q, seg],
        )  # fmt: skip
        order = np.lexsort((seg, dist, owner))  # per point: least distance, then first segment
        first = np.ones(len(order), bool)
        first[1:] = owner[order][1:] != owner[order][:-1]
        return measure[order[first]]

    def _candidate_vertices(self, xy: np.ndarray, line: np.ndarray) -> tuple[np.ndarray, ...]:
        """(C,) point and (C,) vertex indices: every vertex within (nearest-vertex distance +
        reach) of each point, from the squared distances to all its line's vertices (K, P)."""
        # one line (a Polyline's): broadcast its vertices instead of copying them per point
        vertices = self.lines[:1] if len(self.lines) == 1 else self.lines[line]  # (K or 1, P, 2)
        dx = xy[:, 0, None] - vertices[..., 0]
        dy = xy[:, 1, None] - vertices[..., 1]
        d2 = dx * dx + dy * dy  # (K, P)
        radius = (np.sqrt(d2.min(1)) + self.reach[line]) * (1.0 + 1e-9) + 1e-9  # margin
        return np.nonzero(d2 <= (radius * radius)[:, None])


DENSE_QUERY_POINTS = 20_000  # queries larger than this use the resampled tree
SMALL_QUERY_POINTS = 32  # projections of at most this many points go straight to shapely


class Polyline:
    """A centreline with a vertex KD-tree: exact shapely-equal answers for distance thresholds
    and projections, computing exact segment geometry only where vertex bounds are ambiguous."""

    def __init__(self, points: np.ndarray) -> None:
        from scipy.spatial import cKDTree

        self.points = np.asarray(points, np.float64)
        seg = np.linalg.norm(np.diff(self.points, axis=0), axis=1)
        self.arc = np.concatenate([[0.0], np.cumsum(seg)])
        self.max_segment = float(seg.max()) if len(seg) else 0.0
        self.locator = LineLocator(self.points)  # exact shapely projections of a few points
        self.tree = cKDTree(self.points)
        self.line = shapely.LineString(self.points)

    @cached_property
    def _dense(self) -> tuple[cKDTree, float]:
        """Points on the line every <= 0.1 m (built on first use by a large query): their
        nearest distance brackets the line distance within 0.05 m."""
        from scipy.spatial import cKDTree

        seg = np.diff(self.arc)
        steps = np.maximum(np.ceil(seg / 0.1).astype(int), 1)
        owner = np.repeat(np.arange(len(seg)), steps)  # segment of every dense point
        first = np.repeat(np.cumsum(steps) - steps, steps)
        frac = (np.arange(len(owner)) - first + 1) / steps[owner]
        between = self.points[owner] + (self.points[owner + 1] - self.points[owner]) * frac[:, None]
        dense = np.concatenate([self.points[:1], between])
        return cKDTree(dense), float((seg / steps).max()) if len(seg) else 0.0

    def _nearest(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact nearest line point over the segments next to the 16 nearest vertices:
        (P,) distance, (P,) arc length, (P,) complete. Complete when every vertex within
        (distance + max segment) was examined: both ends of the nearest segment lie there."""
        k = min(16, len(self.points))
        d, idx = self.tree.query(xy, k=k)
        d, idx = d.reshape(len(xy), k), idx.reshape(len(xy), k)
        seg = np.clip(np.concatenate([idx - 1, idx], 1), 0, len(self.points) - 2)  # (P, 2k)
        a, b = self.points[seg], self.points[seg + 1]  # (P, 2k, 2)
        ab = b - a
        t = np.clip(((xy[:, None] - a) * ab).sum(-1) / np.maximum((ab**2).sum(-1), 1e-18), 0.0, 1.0)
        dist = np.linalg.norm(xy[:, None] - (a + t[..., None] * ab), axis=-1)  # (P, 2k)
        best_d = dist.min(1)
        tied = dist <= best_d[:, None] + 1e-9
        best = np.argmin(np.where(tied, seg, 1 << 30), axis=1)  # first segment on ties
        rows = np.arange(len(xy))
        s = seg[rows, best]
        arc = self.arc[s] + t[rows, best] * (self.arc[s + 1] - self.arc[s])
        complete = (d[:, -1] > best_d + self.max_segment) | (k == len(self.points))
        return best_d, arc, complete

    def distance_exceeds(
        self, xy: np.ndarray, limit: float, call_size: int | None = None
    ) -> np.ndarray:
        """(P, 2) -> (P,) shapely distance(point, line) > limit. Any point of a segment lies
        within max_segment / 2 of a vertex, so the nearest-vertex distance d bounds the line
        distance to [d - max_segment / 2, d] (here on the 0.1 m resampled points); only points
        in between are computed exactly. `call_size`: answer as consecutive calls of that many
        points would (the method depends on a call's size, a point's answer on nothing else)."""
        dense = (len(xy) if call_size is None else call_size) > DENSE_QUERY_POINTS
        tree, step = self._dense if dense else (self.tree, self.max_segment)
        d, _ = tree.query(xy)
        out = d - step / 2.0 > limit
        unsure = np.flatnonzero((d > limit) & ~out)
        if len(unsure):
            dist, _, complete = self._nearest(xy[unsure])
            out[unsure] = dist > limit
            redo = unsure[~complete]
            if len(redo):
                out[redo] = shapely.distance(shapely.points(xy[redo]), self.line) > limit
        return out

    def project(self, xy: np.ndarray) -> np.ndarray:
        """(P, 2) -> (P,) arc length of the nearest line point (shapely line_locate_point)."""
        return self.project_batched(xy, len(xy))

    def project_batched(self, xy: np.ndarray, call_size: int) -> np.ndarray:
        """project() of (P, 2) points as consecutive calls of `call_size` points each would
        answer, in one pass (the method depends on a call's size, a point's answer on nothing
        else)."""
        if len(self.points) < 2:
            return np.zeros(len(xy))
        if call_size <= SMALL_QUERY_POINTS:  # a few points: GEOS's own answer, computed locally
            return self.locator.locate(xy)
        _, out, complete = self._nearest(xy)
        redo = np.flatnonzero(~complete)
        if len(redo):
            out[redo] = self.locator.locate(xy[redo])
        return out


_RECENT_POLYLINES: OrderedDict[tuple[tuple[int, ...], bytes], Polyline] = OrderedDict()
RECENT_POLYLINES = 16


def shared_polyline(points: np.ndarray) -> Polyline:
    """Polyline(points), shared by the scenes with the same centreline (the scenes of a log
    mostly follow one route), so its KD-tree and LineString are built once; equal inputs, so
    equal answers."""
    points = np.asarray(points, np.float64)
    key = (points.shape, points.tobytes())
    line = _RECENT_POLYLINES.get(key)
    if line is None:
        line = _RECENT_POLYLINES[key] = Polyline(points)
        if len(_RECENT_POLYLINES) > RECENT_POLYLINES:
            _RECENT_POLYLINES.popitem(last=False)
    else:
        _RECENT_POLYLINES.move_to_end(key)
    return line
