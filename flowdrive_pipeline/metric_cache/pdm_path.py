"""PDM-Closed's path: a discrete (x, y, heading) polyline with arc-length interpolation.

navsim `pdm_planner/utils/pdm_path.py::PDMPath` and `pdm_geometry_utils.py`
(`calculate_progress`, `parallel_discrete_path`), with the same arithmetic so IDM proposals
land on the same poses:

    path = PDMPath(discrete_centerline(map_api, lanes))   # (P, 3), repeated vertices kept
    left = path.parallel(1.0)                             # vertices shifted along their normal
    poses = path.interpolate(progress)                    # (K, 3)
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
import shapely


class PDMPath:
    """(P, 3) discrete path; progress is the cumulative vertex distance."""

    def __init__(self, discrete: np.ndarray) -> None:
        self.discrete = np.asarray(discrete, np.float64)  # headings as given (for offsets)
        self.states = self.discrete.copy()
        self.states[:, 2] = np.unwrap(self.states[:, 2], axis=0)
        # pdm_geometry_utils.calculate_progress
        diffs = np.concatenate(
            ([np.diff(self.discrete[:, 0])], [np.diff(self.discrete[:, 1])]), axis=0
        )
        self.progress = np.cumsum(np.append(0.0, np.linalg.norm(diffs, axis=0)))

    @property
    def length(self) -> float:
        return float(self.progress[-1])

    @cached_property
    def line(self) -> shapely.LineString:
        return shapely.linestrings(self.states[:, :2])

    def project(self, points: np.ndarray) -> np.ndarray:
        """(K, 2) points or (K,) geometries -> (K,) arc length of the nearest point (shapely)."""
        geoms = points if points.dtype == object else shapely.points(points)
        return shapely.line_locate_point(self.line, geoms)

    def interpolate(self, distances: np.ndarray) -> np.ndarray:
        """(K,) arc lengths -> (K, 3) poses: PDMPath.interpolate = scipy interp1d (linear) over
        the unwrapped states at distances clipped to [1e-5, length], heading normalised."""
        q = np.minimum(np.maximum(np.asarray(distances, np.float64), 1e-5), self.length)
        x = self.progress
        hi = np.minimum(np.maximum(np.searchsorted(x, q), 1), len(x) - 1)
        lo = hi - 1
        slope = (self.states[hi] - self.states[lo]) / (x[hi] - x[lo])[:, None]
        out = slope * (q - x[lo])[:, None] + self.states[lo]
        out[..., 2] = np.arctan2(np.sin(out[..., 2]), np.cos(out[..., 2]))
        out[np.isnan(out)] = 0.0
        return out

    def substring(self, start: float, end: float) -> shapely.LineString:
        """PDMPath.substring: the vertices whose progress lies in [start, end] when there are
        at least two of them (the line starts at a vertex, not at `start`), else shapely's
        exact substring."""
        start = float(np.clip(start, 0.0, self.length))
        end = float(np.clip(end, 0.0, self.length))
        inside = (start <= self.progress) & (self.progress <= end)
        if inside.sum() > 1:
            return shapely.linestrings(self.states[inside, :2])
        from shapely.ops import substring

        return substring(self.line, start, end)

    def parallel(self, offset: float) -> PDMPath:
        """pdm_geometry_utils.parallel_discrete_path: every vertex moved `offset` m along
        heading + pi/2 (to the left for offset > 0), heading kept."""
        theta = self.discrete[:, 2] + np.pi / 2
        shifted = self.discrete.copy()
        shifted[:, 0] = self.discrete[:, 0] + np.cos(theta) * offset
        shifted[:, 1] = self.discrete[:, 1] + np.sin(theta) * offset
        return PDMPath(shifted)
