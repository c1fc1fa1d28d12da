"""Fields against a direct, per-point evaluation of FlowDrive eq. 2 and 3 on hand-built scenes."""

from __future__ import annotations

import math

import numpy as np
import shapely

from flowdrive_pipeline.fields.potentials import (
    FieldGrid,
    RouteCenterlines,
    flow,
    lane_attraction_field,
    project_on_lines,
    risk_potential_field,
)


def test_grid_centres_follow_the_bev_convention() -> None:
    grid = FieldGrid(-4.0, 4.0, -2.0, 2.0, 1.0)
    centres = grid.centres()
    assert grid.shape == (8, 4) and centres.shape == (8, 4, 2)
    np.testing.assert_allclose(centres[0, 0], [-3.5, -1.5])
    np.testing.assert_allclose(centres[7, 3], [3.5, 1.5])
    np.testing.assert_allclose(centres[2, 1], [-1.5, -0.5])  # axis 0 is x, axis 1 is y


def test_risk_field_matches_eq2_at_sample_points() -> None:
    agents = np.array([[10.0, 0.0], [-5.0, 7.0], [20.0, -20.0]])
    sigma, eta = 10.0, 0.5
    points = np.array([[0.0, 0.0], [10.0, 0.0], [-5.0, 5.0], [31.5, -31.5]])
    got = risk_potential_field(points, agents, sigma, eta)
    for p, value in zip(points, got, strict=True):
        direct = sum(eta * math.exp(-((p[0] - a[0]) ** 2 + (p[1] - a[1]) ** 2) / (2 * sigma**2))
                     for a in agents)
        assert math.isclose(value, direct, rel_tol=1e-12)
    # at an agent with the others far away, the field is eta
    assert math.isclose(risk_potential_field(np.array([[0.0, 0.0]]), np.array([[0.0, 0.0]]),
                                             1.0, 0.7)[0], 0.7)


def test_risk_field_without_agents_is_zero() -> None:
    assert not risk_potential_field(FieldGrid().centres(), np.zeros((0, 2)), 10.0, 1.0).any()


def test_lane_field_matches_eq3_on_a_straight_lane() -> None:
    # one centerline y = 2 from x = -40 to x = 60: L = 100, s = x + 40, d = |y - 2|
    line = shapely.LineString([(-40, 2), (60, 2)])
    route = RouteCenterlines(np.array([line]), line)
    points = np.array([[0.0, 0.0], [10.0, 5.0], [-30.0, -1.0], [59.0, 2.0]])
    got = lane_attraction_field(points, route, k_lat=1.0, k_lon=10.0)
    for (x, y), value in zip(points, got, strict=True):
        direct = 0.5 * 1.0 * (y - 2.0) ** 2 + 10.0 * (100.0 - (x + 40.0))
        assert math.isclose(value, direct, rel_tol=1e-9)


def test_lane_field_nearest_centerline_and_progress_on_the_route_path() -> None:
    # route path A (x -50..0, y 0) then B (x 0..50); C: a parallel route lane at y = 10
    lines = np.array([shapely.LineString([(-50, 0), (0, 0)]), shapely.LineString([(0, 0), (50, 0)]),
                      shapely.LineString([(-50, 10), (50, 10)])])
    route = RouteCenterlines(lines, shapely.LineString([(-50, 0), (0, 0), (50, 0)]))
    points = np.array([[-20.0, 1.0], [20.0, -2.0], [0.0, 8.0]])
    got = lane_attraction_field(points, route, k_lat=2.0, k_lon=1.0)
    expected = [
        0.5 * 2 * 1.0**2 + (100 - 30),  # d 1 to A, s = 30 on the path, L = 100
        0.5 * 2 * 2.0**2 + (100 - 70),  # d 2 to B, s = 70
        0.5 * 2 * 2.0**2 + (100 - 50),  # nearest is C (d 2); progress s = 50 from the path
    ]
    np.testing.assert_allclose(got, expected)
    # continuous across the A -> B boundary (no sawtooth at lane ends)
    across = lane_attraction_field(np.array([[-0.01, 0.0], [0.01, 0.0]]), route, 1.0, 1.0)
    assert abs(across[0] - across[1]) < 0.05


def test_flow_is_the_negative_gradient_per_metre() -> None:
    grid = FieldGrid(-4.0, 4.0, -4.0, 4.0, 0.5)
    c = grid.centres()
    field = 3.0 * c[..., 0] - 2.0 * c[..., 1]  # U = 3x - 2y -> flow = (-3, 2)
    f = flow(field, grid.resolution)
    assert f.shape == (2, 16, 16)
    np.testing.assert_allclose(f[0], -3.0)
    np.testing.assert_allclose(f[1], 2.0)


def test_segment_projection_agrees_with_shapely() -> None:
    rng = np.random.default_rng(1)
    xs = np.linspace(-30, 30, 61)
    lines = np.array([shapely.LineString(np.stack([xs, 5 * np.sin(xs / 7)], -1)),
                      shapely.LineString([(-30, 20), (0, 25), (30, 18)])])
    points = rng.uniform(-35, 35, (500, 2))
    line_of, d, s = project_on_lines(points, lines, tile_m=5.0)
    cells = shapely.points(points)
    dists = np.stack([shapely.distance(cells, line) for line in lines], 1)  # (P, 2)
    np.testing.assert_array_equal(line_of, dists.argmin(1))
    np.testing.assert_allclose(d, dists.min(1), atol=1e-9)
    np.testing.assert_allclose(s, shapely.line_locate_point(lines[line_of], cells), atol=1e-9)

