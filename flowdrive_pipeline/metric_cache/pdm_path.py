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

from flowdrive_pipeline.pdm.geometry_ops import LineLocator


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

    @cached_property
    def locator(self) -> LineLocator:
        return LineLocator(self.states[:, :2])

    def project(self, points: np.ndarray) -> np.ndarray:
        """(K, 2) points or (K,) point geometries -> (K,) arc length of the nearest point
        (shapely line_locate_point on `line`, bit for bit)."""
        xy = shapely.get_coordinates(points) if points.dtype == object else points
        return self.locator.locate(xy)

    def interpolate(self, distances: np.ndarray) -> np.ndarray:
        """(K,) arc lengths -> (K, 3) poses: PDMPath.interpolate = scipy interp1d (linear) over
        the unwrapped states at distances clipped to [1e-5, length], heading normalised."""
        return ParallelPaths([self]).interpolate(np.asarray(distances, np.float64)[None])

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



class ParallelPaths:
    """PDMPath.interpolate and .project of Q paths with the same vertex count (a path and its
    parallels) at once; each row equals its own path's answer."""

    def __init__(self, paths: list[PDMPath]) -> None:
        self.paths = paths
        self.progress = np.stack([p.progress for p in paths])  # (Q, P)
        self.states = np.stack([p.states for p in paths])  # (Q, P, 3)
        self.length = self.progress[:, -1:]  # (Q, 1)
        self.locator = LineLocator(self.states[..., :2])  # the paths' `line`s

    def interpolate(self, distances: np.ndarray) -> np.ndarray:
        """(Q, K) arc lengths -> (Q * K, 3) poses, path-major."""
        x, num_p = self.progress, self.progress.shape[1]
        q = np.minimum(np.maximum(distances, 1e-5), self.length)  # (Q, K)
        hi = np.stack([np.searchsorted(xq, qq) for xq, qq in zip(x, q, strict=True)])
        hi = np.minimum(np.maximum(hi, 1), num_p - 1)
        lo = hi - 1
        path = np.arange(len(x))[:, None]  # (Q, 1)
        x_lo, s_lo = x[path, lo], self.states[path, lo]  # (Q, K), (Q, K, 3)
        slope = (self.states[path, hi] - s_lo) / (x[path, hi] - x_lo)[..., None]
        out = slope * (q - x_lo)[..., None] + s_lo
        out[..., 2] = np.arctan2(np.sin(out[..., 2]), np.cos(out[..., 2]))
        out[np.isnan(out)] = 0.0
        return out.reshape(-1, 3)
