"""Camera rigs, the render map and the pinhole renderer on a hand-built straight road."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from flowdrive_pipeline.geometry import local_to_global
from flowdrive_pipeline.navsim import map_api as layers
from flowdrive_pipeline.navsim.map_api import MapAPI, MapLayer
from flowdrive_pipeline.synth.sensors.camera import (
    CLASS_COLORS,
    GROUND_COLORS,
    build_render_map,
    clip_polygon,
    project,
    render_camera,
    shade,
    world_to_camera,
)
from flowdrive_pipeline.synth.sensors.render_map import Material
from flowdrive_pipeline.synth.sensors.rigs import LIDAR2EGO, default_camera_rigs

W, H = 320, 180
LANE_CENTRE = 1.75  # y of the left-hand lane centre on the test road


def _layer(name: str, geometries: list[shapely.Geometry], first_fid: int) -> MapLayer:
    fids = np.arange(first_fid, first_fid + len(geometries), dtype=np.int64)
    return MapLayer(name, fids, np.array(geometries, dtype=object))


def straight_road() -> MapAPI:
    """Two opposing 2-lane roadblocks along x (y in [-7, 7]), sidewalks, one crosswalk."""
    x0, x1 = -200.0, 200.0
    return MapAPI("test", {
        layers.LANE_GROUPS: _layer(layers.LANE_GROUPS, [shapely.box(x0, 0, x1, 7),
                                                        shapely.box(x0, -7, x1, 0)], 1),
        layers.BOUNDARIES: _layer(layers.BOUNDARIES, [
            shapely.LineString([(x0, y), (x1, y)]) for y in (7.0, 3.5, 0.0, -3.5, -7.0)], 10),
        layers.WALKWAYS: _layer(layers.WALKWAYS, [shapely.box(x0, 7.3, x1, 10),
                                                  shapely.box(x0, -10, x1, -7.3)], 20),
        layers.CROSSWALKS: _layer(layers.CROSSWALKS, [shapely.box(60, -7, 64, 7)], 30),
    })


@pytest.fixture(scope="module")
def road():
    return build_render_map(straight_road())


@pytest.fixture(scope="module")
def rigs():
    return default_camera_rigs(W, H)


EGO = np.array([0.0, LANE_CENTRE, 0.0])


def _class_of(pixel: np.ndarray) -> str:
    """The class whose (unshaded) colour has the closest chromaticity to `pixel`."""
    def chroma(c: np.ndarray) -> np.ndarray:
        return np.asarray(c, float) / max(float(np.sum(c)), 1.0)
    return min(CLASS_COLORS, key=lambda n: np.linalg.norm(chroma(CLASS_COLORS[n]) - chroma(pixel)))


def test_rigs_match_navsim_and_transfuser_crop(rigs):
    assert list(rigs) == ["CAM_F0", "CAM_L0", "CAM_L1", "CAM_L2", "CAM_R0", "CAM_R1", "CAM_R2",
                          "CAM_B0"]
    f0, l0, b0 = rigs["CAM_F0"], rigs["CAM_L0"], rigs["CAM_B0"]
    np.testing.assert_allclose(f0.sensor2lidar_rotation @ [0, 0, 1], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(b0.sensor2lidar_rotation @ [0, 0, 1], [-1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(f0.sensor2lidar_rotation @ [1, 0, 0], [0, -1, 0], atol=1e-12)
    left = l0.sensor2lidar_rotation @ [0, 0, 1]
    assert np.rad2deg(np.arctan2(left[1], left[0])) == pytest.approx(55.0)
    # TransFuser crop l0[:, 416:-416] | f0 at 1920 px: F0's right edge meets L0's crop edge.
    fx = f0.intrinsic[0, 0] * 1920 / W
    f0_half = np.rad2deg(np.arctan(960 / fx))
    l0_crop_inner = 55.0 - np.rad2deg(np.arctan(544 / fx))
    assert abs(f0_half - l0_crop_inner) < 0.5
    assert f0.distortion.shape == (5,)
    assert LIDAR2EGO[2, 3] > 1.78  # above the Pacifica roof


def test_point_lands_on_expected_pixel(rigs):
    rig = rigs["CAM_F0"]
    ego = np.array([5.0, -3.0, np.pi / 2])
    camera_in_ego = (LIDAR2EGO @ np.append(rig.sensor2lidar_translation, 1.0))[:3]  # (3,)
    # 10 m ahead of the camera, 1 m to its left, at its height -> u = cx - fx / 10, v = cy.
    ahead = camera_in_ego + np.array([10.0, 1.0, 0.0])
    world = np.append(local_to_global(ahead[:2], ego), ahead[2])
    cam = (world_to_camera(ego, rig) @ np.append(world, 1.0))[:3]
    np.testing.assert_allclose(cam, [-1.0, 0.0, 10.0], atol=1e-9)
    uv = project(cam[None], rig.intrinsic)[0]
    fx, cx, cy = rig.intrinsic[0, 0], rig.intrinsic[0, 2], rig.intrinsic[1, 2]
    np.testing.assert_allclose(uv, [cx - fx / 10.0, cy], atol=1e-9)


def test_box_in_front_shows_its_class_colour_at_the_centre(road, rigs):
    boxes = np.array([[12.0, LANE_CENTRE, 1.75, 9.0, 2.5, 3.5, 0.0]])  # a bus: windows higher up
    image = render_camera(road, boxes, ["vehicle"], EGO, rigs["CAM_F0"])
    assert image.shape == (H, W, 3) and image.dtype == np.uint8
    facing_camera = shade(CLASS_COLORS["vehicle"], np.array([-1.0, 0.0, 0.0]))
    np.testing.assert_array_equal(image[H // 2, W // 2], facing_camera)


def test_nearer_box_occludes_farther_one_whatever_the_order(road, rigs):
    near = [8.0, LANE_CENTRE, 1.0, 0.6, 0.6, 2.0, 0.0]
    far = [20.0, LANE_CENTRE, 1.5, 4.5, 6.0, 3.0, 0.0]  # a wide wall: ±39 px at 18 m
    for boxes, names in (([near, far], ["pedestrian", "vehicle"]),
                         ([far, near], ["vehicle", "pedestrian"])):
        image = render_camera(road, np.array(boxes), names, EGO, rigs["CAM_F0"])
        assert _class_of(image[H // 2 + 2, W // 2]) == "pedestrian"
        assert _class_of(image[H // 2 + 2, W // 2 + 25]) == "vehicle"  # beside the pedestrian


def test_boxes_behind_the_camera_never_draw(road, rigs):
    empty = render_camera(road, np.zeros((0, 7)), [], EGO, rigs["CAM_F0"])
    behind = np.array([[-8.0, LANE_CENTRE, 1.0, 4.5, 2.0, 2.0, 0.0]])
    np.testing.assert_array_equal(render_camera(road, behind, ["vehicle"], EGO, rigs["CAM_F0"]),
                                  empty)


def test_box_across_the_near_plane_is_clipped_not_mirrored(road, rigs):
    """A long box beside the car, half behind the camera, may only draw on the left."""
    empty = render_camera(road, np.zeros((0, 7)), [], EGO, rigs["CAM_F0"])
    beside = np.array([[2.0, LANE_CENTRE + 3.0, 1.0, 12.0, 1.0, 2.0, 0.0]])
    image = render_camera(road, beside, ["barrier"], EGO, rigs["CAM_F0"])
    changed = np.any(image != empty, axis=2)  # (H, W)
    assert changed[:, : W // 2].sum() > 100
    assert changed[:, W // 2 + 2:].sum() == 0


def test_sky_above_horizon_road_below(road, rigs):
    image = render_camera(road, np.zeros((0, 7)), [], EGO, rigs["CAM_F0"])
    sky = image[: H // 2 - 1].reshape(-1, 3).astype(int)
    assert np.all(sky[:, 2] > sky[:, 0] + 20)  # blue everywhere above the horizon
    np.testing.assert_array_equal(image[H - 3, W // 2], GROUND_COLORS[Material.ROAD])
    # The camera looks along the road: the yellow centre line (y = 0) is to the right.
    row = image[H - 3].astype(int)
    yellow = np.flatnonzero((row[:, 0] > 180) & (row[:, 2] < 100))
    assert len(yellow) and yellow.min() > W // 2
    # Kerb and sidewalk on both sides, about 15 m ahead.
    row = image[H // 2 + 25]
    for material in (Material.WALKWAY, Material.KERB):
        hits = np.flatnonzero(np.all(row == GROUND_COLORS[material], axis=1))
        assert hits.min() < W // 2 < hits.max(), material


def test_degenerate_boxes_are_skipped(road, rigs):
    empty = render_camera(road, np.zeros((0, 7)), [], EGO, rigs["CAM_F0"])
    bad = np.array([[12.0, LANE_CENTRE, np.nan, 4.5, 2.0, 2.5, 0.0],
                    [12.0, LANE_CENTRE, 1.0, 0.0, 2.0, 2.5, 0.0]])
    np.testing.assert_array_equal(render_camera(road, bad, ["vehicle"] * 2, EGO, rigs["CAM_F0"]),
                                  empty)


def test_render_map_classifies_lane_lines(road):
    by_material = {layer.material: layer.polygons for layer in road.layers}
    def ys(material: Material) -> set[float]:
        centroids = shapely.get_coordinates(shapely.centroid(by_material[material]))
        return set(np.round(np.abs(centroids[:, 1]), 1))
    assert ys(Material.CENTER_LINE) == {0.0}
    assert ys(Material.LANE_DASH) == {3.5}
    assert ys(Material.EDGE_LINE) == {7.0}
    dash_lengths = shapely.length(by_material[Material.LANE_DASH]) / 2.0  # ≈ dash length
    assert np.all(np.abs(dash_lengths - 3.0) < 0.2)
    # Lane lines stop at the crosswalk (x in [60, 64]); it has zebra stripes instead.
    dash_x = shapely.get_coordinates(by_material[Material.LANE_DASH])[:, 0]
    assert not np.any((dash_x > 60.01) & (dash_x < 63.99))
    assert len(by_material[Material.CROSSWALK]) == 14  # 14 m across, 0.5 m bars, 0.5 m gaps


def test_clip_polygon_near_plane():
    square = np.array([[-1.0, 0.0, -1.0], [1.0, 0.0, -1.0], [1.0, 0.0, 3.0], [-1.0, 0.0, 3.0]])
    near = np.array([[0.0, 0.0, 1.0, -1.0]])  # keep z >= 1
    clipped = clip_polygon(square, near)
    assert clipped[:, 2].min() == pytest.approx(1.0)
    assert shapely.Polygon(clipped[:, [0, 2]]).area == pytest.approx(4.0)
    assert len(clip_polygon(square, np.array([[0.0, 0.0, 1.0, -5.0]]))) == 0
