"""The vectorised geometry equals shapely."""

from __future__ import annotations

import numpy as np
import shapely

from flowdrive_pipeline.geometry import box_corners
from flowdrive_pipeline.pdm.geometry_ops import (
    LineLocator,
    Polyline,
    boxes_intersect,
    segments_intersect_boxes,
)


def _random_boxes(rng: np.random.Generator, n: int) -> np.ndarray:
    poses = np.stack(
        [rng.uniform(-6, 6, n), rng.uniform(-6, 6, n), rng.uniform(-np.pi, np.pi, n)], 1
    )
    return box_corners(poses, rng.uniform(0.5, 5, n), rng.uniform(0.5, 2.5, n))


def test_separating_axes_match_shapely_intersects() -> None:
    rng = np.random.default_rng(1)
    a, b = _random_boxes(rng, 3000), _random_boxes(rng, 3000)
    expected = shapely.intersects(shapely.polygons(a), shapely.polygons(b))
    np.testing.assert_array_equal(boxes_intersect(a, b), expected)
    seg = a[:, [0, 3]]
    expected = shapely.intersects(shapely.linestrings(seg), shapely.polygons(b))
    np.testing.assert_array_equal(segments_intersect_boxes(seg, b), expected)


def test_polyline_matches_shapely_distance_and_projection() -> None:
    t = np.linspace(0, 3 * np.pi, 400)
    line = Polyline(np.stack([t * 10, np.sin(t) * 20], 1))
    xy = np.random.default_rng(2).uniform(-10, 100, (5000, 2))
    dist = shapely.distance(shapely.points(xy), line.line)
    for limit in (0.5, 3.0):
        np.testing.assert_array_equal(line.distance_exceeds(xy, limit), dist > limit)
    expected = shapely.line_locate_point(line.line, shapely.points(xy))
    np.testing.assert_allclose(line.project(xy), expected, atol=1e-3)


def _random_line(rng: np.random.Generator, n: int, lattice: bool) -> np.ndarray:
    steps = rng.normal(0, 1, (n, 2)) * rng.choice([0.1, 1.0, 5.0])
    steps[rng.random(n) < 0.2] = 0.0  # repeated vertices (navsim's discrete paths keep them)
    points = np.cumsum(steps, 0) + rng.normal(0, 100, 2)
    return np.round(points) if lattice else points  # a lattice: many equidistant segments


def test_line_locator_is_shapely_line_locate_point_bit_for_bit() -> None:
    """Random lines and points near them, on vertices, and on a lattice (ties between
    segments): the same float64 bits as GEOS, one line or several parallel ones at once."""
    rng = np.random.default_rng(3)
    for trial in range(120):
        lattice = trial % 4 == 0
        lines = np.stack([_random_line(rng, 150, lattice)] * 2)
        lines[1] += rng.normal(0, 2, 2)  # a shifted copy: the same vertex count
        which = rng.integers(0, 2, 30)
        near = lines[which, rng.integers(0, 150, 30)] + rng.normal(0, 3, (30, 2))
        xy = np.round(near * 2) / 2 if lattice else near
        xy[:5] = lines[which[:5], rng.integers(0, 150, 5)]  # exactly on vertices
        expected = shapely.line_locate_point(shapely.linestrings(lines)[which], shapely.points(xy))
        got = LineLocator(lines).locate(xy, which)
        np.testing.assert_array_equal(got.view(np.int64), expected.view(np.int64))
    v = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 0.0]])  # (1, 0) is as near to both segments
    assert LineLocator(v).locate(np.array([[1.0, 0.0]]))[0] == np.sqrt(2) / 2  # the first
