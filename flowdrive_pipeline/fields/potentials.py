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
    """Route centerlines in the ego frame, each with the route length still ahead of its end."""

    lines: np.ndarray  # (M,) shapely LineStrings, ego frame
    downstream: np.ndarray  # (M,) metres of route after each line's end (0 for the last)

    @property
    def lengths(self) -> np.ndarray:
        return shapely.length(self.lines)


def lane_attraction_field(points: np.ndarray, route: RouteCenterlines, k_lat: float,
                          k_lon: float) -> np.ndarray:
    """FlowDrive eq. 3: U_lane(p) = 1/2 k_lat d(p)^2 + k_lon (L - s(p)).

    d: distance from p to the nearest route centerline; s: arc length of p's projection on that
    centerline from its start; L: the centerline's arc length. The route is a chain of lanes and
    connectors, so L - s is measured to the end of the chain (`route.downstream` is added to L);
    on a single lane this is eq. 3 exactly, and the field has no jumps at lane boundaries.
    points (..., 2) in metres -> (...) field.
    """
    flat = points.reshape(-1, 2)  # (P, 2)
    cells = shapely.points(flat)
    tree = shapely.STRtree(route.lines)
    nearest = tree.query_nearest(cells, all_matches=False)  # (2, P): cell index, line index
    line_of = np.empty(len(flat), np.int64)
    line_of[nearest[0]] = nearest[1]
    lines = route.lines[line_of]  # (P,)
    d = shapely.distance(cells, lines)  # (P,)
    s = shapely.line_locate_point(lines, cells)  # (P,)
    L = route.lengths[line_of] + route.downstream[line_of]  # (P,)
    field = 0.5 * k_lat * d**2 + k_lon * (L - s)
    return field.reshape(points.shape[:-1])


def flow(field: np.ndarray, resolution: float) -> np.ndarray:
    """Negative gradient (2, Hf, Wf): (-dU/dx, -dU/dy) per metre (np.gradient, central
    differences inside, one-sided at the border)."""
    gx, gy = np.gradient(field, resolution)
    return -np.stack([gx, gy])
