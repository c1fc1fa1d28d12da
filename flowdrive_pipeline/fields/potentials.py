"""FlowDrive energy fields on the ego-frame flow-field grid (FlowDrive Sec. 3.2, eq. 2 and 3).

Grid convention (as the LiDAR BEV): axis 0 is x (forward), axis 1 is y (left); cell (i, j) has
its centre at x = x_min + (i + 0.5) * res, y = y_min + (j + 0.5) * res, in metres, ego frame.
Everything here is vectorised over cells (numpy broadcasting, shapely 2 array functions).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely


@dataclass(frozen=True)
class FieldGrid:
    x_min: float = -32.0
    x_max: float = 32.0
    y_min: float = -32.0
    y_max: float = 32.0
    resolution: float = 1.0  # metres per cell

    @property
    def shape(self) -> tuple[int, int]:
        """(Hf, Wf) = (cells along x, cells along y)."""
        return (int(round((self.x_max - self.x_min) / self.resolution)),
                int(round((self.y_max - self.y_min) / self.resolution)))

    def centres(self) -> np.ndarray:
        """(Hf, Wf, 2) ego-frame cell centres (x, y) in metres."""
        h, w = self.shape
        xs = self.x_min + (np.arange(h) + 0.5) * self.resolution  # (Hf,)
        ys = self.y_min + (np.arange(w) + 0.5) * self.resolution  # (Wf,)
        return np.stack(np.meshgrid(xs, ys, indexing="ij"), -1)  # (Hf, Wf, 2)


def risk_potential_field(points: np.ndarray, agents_xy: np.ndarray, sigma: float,
                         eta: float) -> np.ndarray:
    """FlowDrive eq. 2: U_risk(p) = sum_i eta * exp(-||p - p_i||^2 / (2 sigma^2)).

    points (..., 2) and agents_xy (N, 2) in metres, sigma in metres -> (...) field.
    """
    if len(agents_xy) == 0:
        return np.zeros(points.shape[:-1])
    diff = points[..., None, :] - agents_xy  # (..., N, 2)
    sq = np.einsum("...nk,...nk->...n", diff, diff)  # (..., N)
    return eta * np.exp(-sq / (2.0 * sigma**2)).sum(-1)


@dataclass(frozen=True)
class RouteCenterlines:
    """Route centerlines in the ego frame and the route path that measures progress."""

    lines: np.ndarray  # (M,) LineStrings: baselines of every route lane and connector
    reference: shapely.LineString  # the route path near the ego (a chain of baselines)
    beyond: float = 0.0  # route length after the reference's end (metres), part of L - s


def _segments(lines: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Segments of all lines: start (S, 2), end (S, 2), owning line (S,), arc length of the
    segment start along its line (S,)."""
    coords, owner = shapely.get_coordinates(lines, return_index=True)  # (V, 2), (V,)
    same = owner[1:] == owner[:-1]  # consecutive vertices of one line form a segment
    start, end, line = coords[:-1][same], coords[1:][same], owner[:-1][same]
    seg_len = np.linalg.norm(end - start, axis=-1)  # (S,)
    cum = np.cumsum(seg_len) - seg_len  # running total over all lines
    first = np.searchsorted(line, line, side="left")  # index of each line's first segment
    return start, end, line, cum - cum[first]


def _project_block(p: np.ndarray, a: np.ndarray, ab: np.ndarray,
                   ab2: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points (B, 2) on segments a (S, 2) + t ab: nearest segment (B,), squared distance (B,),
    projection parameter t in [0, 1] (B,)."""
    apx = p[:, :1] - a[:, 0]  # (B, S)
    apy = p[:, 1:] - a[:, 1]  # (B, S)
    t = np.clip((apx * ab[:, 0] + apy * ab[:, 1]) / ab2, 0.0, 1.0)  # (B, S)
    d2 = (apx - t * ab[:, 0]) ** 2 + (apy - t * ab[:, 1]) ** 2  # (B, S)
    k = d2.argmin(1)  # (B,)
    rows = np.arange(len(p))
    return k, d2[rows, k], t[rows, k]


def project_on_lines(points: np.ndarray, lines: np.ndarray,
                     tile_m: float = 8.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For points (P, 2): nearest line (P,), distance to it (P,), arc length of the projection
    along it (P,). Exact point-to-segment projection in numpy.

    Points are grouped in tiles of `tile_m` metres; a tile only tests the segments that can be
    nearest to one of its points: with c the tile centre, h its half-diagonal and D the distance
    from c to its nearest segment, every point's nearest segment lies within D + 2h of c.
    """
    a, b, line, s0 = _segments(lines)
    ab = b - a  # (S, 2)
    ab2 = np.maximum(np.einsum("sk,sk->s", ab, ab), 1e-12)  # (S,)
    nearest = np.empty(len(points), np.int64)
    dist = np.empty(len(points))
    arc = np.empty(len(points))
    tiles = np.floor((points - points.min(0)) / tile_m).astype(np.int64)  # (P, 2)
    # one integer per tile, ordered as its (column, row) pair: sorting scalars is much cheaper
    # than np.unique(axis=0) over rows
    tile_of = tiles[:, 0] * (tiles[:, 1].max() + 1) + tiles[:, 1]  # (P,)
    order = np.argsort(tile_of, kind="stable")
    groups = np.split(order, np.flatnonzero(np.diff(tile_of[order])) + 1)
    for idx in groups:
        p = points[idx]  # (B, 2)
        lo, hi = p.min(0), p.max(0)
        centre, h = (lo + hi) / 2, float(np.linalg.norm(hi - lo)) / 2
        cd = np.sqrt(_centre_d2(centre, a, ab, ab2))  # (S,)
        keep = np.flatnonzero(cd <= cd.min() + 2 * h + 1e-9)
        k, d2, t = _project_block(p, a[keep], ab[keep], ab2[keep])
        seg = keep[k]
        nearest[idx], dist[idx] = line[seg], np.sqrt(d2)
        arc[idx] = s0[seg] + t * np.sqrt(ab2[seg])
    return nearest, dist, arc


def _centre_d2(c: np.ndarray, a: np.ndarray, ab: np.ndarray, ab2: np.ndarray) -> np.ndarray:
    """(S,) squared distances from one point c (2,) to every segment."""
    ap = c - a  # (S, 2)
    t = np.clip(np.einsum("sk,sk->s", ap, ab) / ab2, 0.0, 1.0)
    off = ap - t[:, None] * ab
    return np.einsum("sk,sk->s", off, off)


def lane_attraction_field(points: np.ndarray, route: RouteCenterlines, k_lat: float,
                          k_lon: float) -> np.ndarray:
    """FlowDrive eq. 3: U_lane(p) = 1/2 k_lat d(p)^2 + k_lon (L - s(p)).

    d: distance from p to the nearest route lane centerline; s: arc length of p's projection on
    the route path (the chain of centerlines from the ego's lane), L: that path's length. On a
    single-lane route this is eq. 3 exactly; measuring s on one path keeps L - s continuous
    across lane ends and consistent between parallel lanes.
    points (..., 2) in metres -> (...) field.
    """
    flat = points.reshape(-1, 2)  # (P, 2)
    _, d, _ = project_on_lines(flat, route.lines)  # (P,)
    _, _, s = project_on_lines(flat, np.array([route.reference], dtype=object))  # (P,)
    field = 0.5 * k_lat * d**2 + k_lon * (route.reference.length + route.beyond - s)
    return field.reshape(points.shape[:-1])


def flow(field: np.ndarray, resolution: float) -> np.ndarray:
    """Negative gradient (2, Hf, Wf): (-dU/dx, -dU/dy) per metre (np.gradient, central
    differences inside, one-sided at the border)."""
    gx, gy = np.gradient(field, resolution)
    return -np.stack([gx, gy])
