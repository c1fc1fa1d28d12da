"""The ray-cast LiDAR on hand-built maps with known answers."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from flowdrive_pipeline.geometry import local_to_global
from flowdrive_pipeline.navsim import map_api as layers
from flowdrive_pipeline.navsim.map_api import MapAPI, MapLayer
from flowdrive_pipeline.synth.sensors.camera import build_render_map
from flowdrive_pipeline.synth.sensors.lidar import (
    CLASS_INTENSITY,
    GROUND_INTENSITY,
    box_hits,
    cast_lidar,
)
from flowdrive_pipeline.synth.sensors.render_map import Material
from flowdrive_pipeline.synth.sensors.rigs import LIDAR2EGO, LIDAR_HEIGHT

EGO = np.array([3.0, 4.0, 0.5])  # rear-axle pose, global
LENGTH, WIDTH, HEIGHT = 4.0, 2.0, 1.6


@pytest.fixture(scope="module")
def bare():
    return build_render_map(MapAPI("bare", {}))


@pytest.fixture(scope="module")
def paved():
    """One big roadblock: every ground return within 80 m is on asphalt."""
    block = MapLayer(layers.LANE_GROUPS, np.array([1]), np.array([shapely.box(-200, -200, 200,
                                                                              200)]))
    return build_render_map(MapAPI("paved", {layers.LANE_GROUPS: block}))


def box_ahead_of_lidar(distance: float) -> np.ndarray:
    """A global box (1, 7) whose centre is `distance` m straight ahead of the LiDAR."""
    lidar_xy = LIDAR2EGO[:2, 3] + np.array([distance, 0.0])  # in the ego frame
    xy = local_to_global(lidar_xy, EGO)
    return np.array([[xy[0], xy[1], HEIGHT / 2, LENGTH, WIDTH, HEIGHT, EGO[2]]])


def test_box_ten_metres_ahead_returns_at_its_near_face(bare):
    cloud = cast_lidar(bare, box_ahead_of_lidar(10.0), EGO, np.random.default_rng(0))
    above_ground = cloud[cloud[:, 2] + LIDAR_HEIGHT > 0.2]  # the TransFuser height split
    assert len(above_ground) > 50
    near_face = np.abs(above_ground[:, 0] - (10.0 - LENGTH / 2)) < 0.1
    assert near_face.mean() > 0.8
    # The rest come down on the roof (the sensor is 0.35 m above it).
    np.testing.assert_allclose(above_ground[~near_face, 2], HEIGHT - LIDAR_HEIGHT, atol=0.05)
    assert np.abs(above_ground[:, 1]).max() <= WIDTH / 2 + 0.05
    assert above_ground[:, 2].max() <= HEIGHT - LIDAR_HEIGHT + 0.05
    # Nothing is seen through the box: no ground returns in its shadow.
    ground = cloud[:, 2] + LIDAR_HEIGHT < 0.1
    shadow = ground & (cloud[:, 0] > 8.2) & (np.abs(cloud[:, 1]) < WIDTH / 2 - 0.2)
    assert not shadow.any()


def test_ground_returns_lie_on_the_ground(bare):
    cloud = cast_lidar(bare, np.zeros((0, 7)), EGO, np.random.default_rng(0))
    np.testing.assert_allclose(cloud[:, 2], -LIDAR_HEIGHT, atol=0.05)
    ego = cast_lidar(bare, np.zeros((0, 7)), EGO, np.random.default_rng(0), frame="ego")
    np.testing.assert_allclose(ego[:, 2], 0.0, atol=0.05)
    np.testing.assert_allclose(ego[:, 0] - cloud[:, 0], LIDAR2EGO[0, 3], atol=1e-5)


def test_columns_rings_ids_range_and_dtype(bare):
    cloud = cast_lidar(bare, box_ahead_of_lidar(10.0), EGO, np.random.default_rng(1),
                       num_beams=16, azimuth_steps=256, max_range=30.0)
    assert cloud.dtype == np.float32 and cloud.ndim == 2 and cloud.shape[1] == 6
    rings, ids = cloud[:, 4], cloud[:, 5]
    assert np.all(rings == np.round(rings)) and rings.min() >= 0 and rings.max() < 16
    assert set(np.unique(ids)) == {0.0, 1.0, 2.0, 3.0, 4.0}
    assert np.linalg.norm(cloud[:, :3], axis=1).max() <= 30.0 + 0.1
    # Only beams below the horizon reach the ground within 30 m: ring 0 (−25°) does.
    assert 0.0 in rings


def test_deterministic_for_a_seed(bare):
    boxes = box_ahead_of_lidar(10.0)
    a = cast_lidar(bare, boxes, EGO, np.random.default_rng(7))
    b = cast_lidar(bare, boxes, EGO, np.random.default_rng(7))
    c = cast_lidar(bare, boxes, EGO, np.random.default_rng(8))
    np.testing.assert_array_equal(a, b)
    assert a.shape == c.shape and not np.array_equal(a, c)


def test_intensity_by_material(paved):
    cloud = cast_lidar(paved, box_ahead_of_lidar(10.0), EGO, np.random.default_rng(0),
                       names=["traffic_cone"])
    on_box = cloud[:, 2] + LIDAR_HEIGHT > 0.2
    assert np.median(cloud[on_box, 3]) == pytest.approx(CLASS_INTENSITY["traffic_cone"], abs=3)
    assert np.median(cloud[~on_box, 3]) == pytest.approx(GROUND_INTENSITY[Material.ROAD], abs=3)
    far = ~on_box & (np.abs(cloud[:, :2]).max(1) > 40.0)  # on the coarse material grid
    assert far.sum() > 100
    assert np.median(cloud[far, 3]) == pytest.approx(GROUND_INTENSITY[Material.ROAD], abs=3)


def test_slab_test_hits_a_rotated_box_corner():
    """A ray along +x meets a 2 m cube at x = 10 turned 45°: at its corner, 10 − √2."""
    directions = np.array([[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]])  # (1 beam, 2 columns, 3)
    boxes = np.array([[10.0, 0.0, 0.0, 2.0, 2.0, 2.0, np.pi / 4]])
    t, box = box_hits(directions, boxes, [np.array([0, 1])])
    assert t[0] == pytest.approx(10.0 - np.sqrt(2.0))
    assert box.tolist() == [0, -1] and np.isinf(t[1])


def test_the_sensors_own_car_is_not_seen(bare):
    """A box around the sensor (the ego's own footprint) gives no returns."""
    own = box_ahead_of_lidar(0.0)
    with_own = cast_lidar(bare, own, EGO, np.random.default_rng(0))
    without = cast_lidar(bare, np.zeros((0, 7)), EGO, np.random.default_rng(0))
    np.testing.assert_array_equal(with_own, without)
