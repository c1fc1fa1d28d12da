from __future__ import annotations

import numpy as np

from flowdrive_pipeline.synth.map.polyline import Polyline, offset, quintic_curve, resample


def test_resample_spacing_and_ends() -> None:
    pts = resample(np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 5.0]]))
    assert np.allclose(pts[0], [0, 0]) and np.allclose(pts[-1], [10, 5])
    assert np.allclose(np.linalg.norm(np.diff(pts, axis=0), axis=1), 0.5)


def test_offset_of_a_straight_line_is_parallel() -> None:
    left = offset(resample(np.array([[0.0, 0.0], [10.0, 0.0]])), 2.0)
    assert np.allclose(left[:, 1], 2.0)


def test_quintic_matches_end_poses_with_zero_end_curvature() -> None:
    line = Polyline(
        resample(quintic_curve(np.array([0.0, 0.0]), 0.0, np.array([20.0, 20.0]), np.pi / 2))
    )
    assert np.allclose(line.pose_at(0.0), [0, 0, 0], atol=0.01)
    end = line.pose_at(line.length)
    assert np.allclose(end[:2], [20, 20]) and np.isclose(end[2], np.pi / 2, atol=0.02)
    assert abs(line.curvature[0]) < 0.01 and abs(line.curvature[-1]) < 0.01
    assert line.curvature.max() > 0.05  # a left turn: positive curvature in the middle


def test_pose_at_interpolates_and_clamps() -> None:
    line = Polyline(resample(np.array([[0.0, 0.0], [10.0, 0.0]])))
    assert np.allclose(line.pose_at(np.array([2.25, 20.0])), [[2.25, 0, 0], [10, 0, 0]])


def test_pose_at_one_station_gives_the_bits_of_the_array_path() -> None:
    # the simulation's scalar fast path must not change a generated world by one ulp
    line = Polyline(quintic_curve(np.array([0.0, 0.0]), 0.0, np.array([30.0, 12.0]), 1.2, 97))
    rng = np.random.default_rng(0)
    stations = [-2.0, 0.0, line.length, line.length + 1.0, *line.stations[[3, 40]],
                *rng.uniform(0.0, line.length, 200)]  # fmt: skip
    batch = line.pose_at(np.array(stations))  # (S, 3)
    for s, expected in zip(stations, batch, strict=True):
        np.testing.assert_array_equal(line.pose_at(float(s)), expected)
        np.testing.assert_array_equal(line.pose_at(np.float64(s)), expected)
