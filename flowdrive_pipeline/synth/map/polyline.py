"""Dense polylines: resampling, offsets, smooth curves and station lookups.

Every lane, connector and sidewalk of the synthetic world is a polyline resampled to 0.5 m
vertices (reference nuplan_maps.md: navsim compares the ego with baseline *vertices*).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

VERTEX_SPACING = 0.5  # metres between baseline-path vertices


def resample(points: np.ndarray, spacing: float = VERTEX_SPACING) -> np.ndarray:
    """(M, 2) polyline -> (K, 2) with vertices every `spacing` m along it (ends kept)."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)  # (M-1,)
    keep = np.concatenate([[True], seg > 1e-9])
    points, s = points[keep], np.concatenate([[0.0], np.cumsum(seg[seg > 1e-9])])
    n = max(2, int(np.ceil(s[-1] / spacing)) + 1)
    stations = np.linspace(0.0, s[-1], n)
    return np.stack(
        [np.interp(stations, s, points[:, 0]), np.interp(stations, s, points[:, 1])], -1
    )


def tangents(points: np.ndarray) -> np.ndarray:
    """(M, 2) unit tangents of a polyline (central differences)."""
    d = np.gradient(points, axis=0)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def offset(points: np.ndarray, distance: float) -> np.ndarray:
    """The polyline shifted `distance` m to its left (negative: right), then resampled."""
    t = tangents(points)
    normal = np.stack([-t[:, 1], t[:, 0]], -1)  # (M, 2) left normals
    return resample(points + distance * normal)


def quintic_curve(p0: np.ndarray, h0: float, p1: np.ndarray, h1: float, n: int = 400) -> np.ndarray:
    """Quintic Hermite curve from pose (p0, h0) to (p1, h1) with zero curvature at both ends.

    Zero second derivatives at the ends make curvature continuous where the curve meets a
    straight lane, so the yaw rate of a vehicle following it has no step (history comfort,
    navsim_v2_metrics.md §1.3.8).
    """
    chord = float(np.linalg.norm(p1 - p0))
    m0 = chord * np.array([np.cos(h0), np.sin(h0)])
    m1 = chord * np.array([np.cos(h1), np.sin(h1)])
    t = np.linspace(0.0, 1.0, n)[:, None]  # (n, 1)
    h00 = 1 - 10 * t**3 + 15 * t**4 - 6 * t**5
    h10 = t - 6 * t**3 + 8 * t**4 - 3 * t**5
    h01 = 10 * t**3 - 15 * t**4 + 6 * t**5
    h11 = -4 * t**3 + 7 * t**4 - 3 * t**5
    return h00 * p0 + h10 * m0 + h01 * p1 + h11 * m1  # (n, 2)


def straight(p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
    return resample(np.stack([p0, p1]))


@dataclass(frozen=True)
class Polyline:
    """A resampled polyline with stations, headings and curvature for interpolation."""

    points: np.ndarray  # (M, 2)

    @cached_property
    def stations(self) -> np.ndarray:  # (M,) arc length from the start
        seg = np.linalg.norm(np.diff(self.points, axis=0), axis=1)
        return np.concatenate([[0.0], np.cumsum(seg)])

    @cached_property
    def length(self) -> float:
        return float(self.stations[-1])

    @cached_property
    def headings(self) -> np.ndarray:  # (M,) unwrapped
        t = tangents(self.points)
        return np.unwrap(np.arctan2(t[:, 1], t[:, 0]))

    @cached_property
    def curvature(self) -> np.ndarray:  # (M,) signed, 1/m (left positive)
        return np.gradient(self.headings, self.stations)

    @cached_property
    def _table(self) -> np.ndarray:  # (M, 3) x, y, heading
        return np.column_stack([self.points, self.headings])

    @cached_property
    def _rows(self) -> tuple[list[float], list[list[float]]]:  # stations, _table as lists
        return self.stations.tolist(), self._table.tolist()

    def pose_at(self, s: np.ndarray | float) -> np.ndarray:
        """(..., 3) x, y, heading at stations `s` (clamped to the polyline); linear."""
        if isinstance(s, float) and math.isfinite(s):
            return np.array(self._pose_at_float(s))
        s = np.asarray(s, dtype=np.float64)
        st = self.stations
        k = np.clip(np.searchsorted(st, s, side="right") - 1, 0, len(st) - 2)
        w = np.clip((s - st[k]) / np.maximum(st[k + 1] - st[k], 1e-12), 0.0, 1.0)[..., None]
        return self._table[k] * (1.0 - w) + self._table[k + 1] * w

    def _pose_at_float(self, s: float) -> list[float]:
        """pose_at for one finite station in Python floats: the same operations in the same
        order as the array path (so the same bits), without numpy's per-call overhead; the
        simulation asks for one station at a time ~10^5 times per log."""
        st, table = self._rows
        k = min(max(bisect.bisect_right(st, s) - 1, 0), len(st) - 2)
        w = min(max((s - st[k]) / max(st[k + 1] - st[k], 1e-12), 0.0), 1.0)
        return [a * (1.0 - w) + b * w for a, b in zip(table[k], table[k + 1], strict=True)]

    def curvature_at(self, s: np.ndarray | float) -> np.ndarray:
        return np.interp(s, self.stations, self.curvature)
