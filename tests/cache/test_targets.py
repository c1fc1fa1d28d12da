from __future__ import annotations

from collections.abc import Callable

import numpy as np
import shapely

from flowdrive_pipeline.cache import targets as tgt
from flowdrive_pipeline.geometry import local_to_global
from flowdrive_pipeline.navsim import map_api as m
from flowdrive_pipeline.navsim.map_api import MapAPI, MapLayer
from flowdrive_pipeline.navsim.scene import Annotations, Frame

FrameAt = Callable[[np.ndarray], Frame]



def test_agent_targets_keep_nearest_vehicles_in_range() -> None:
    xs = np.arange(1, 36, dtype=float)  # 35 vehicles at x = 1..35 (x = 33..35 out of range)
    boxes = np.zeros((37, 7))
    boxes[:35, 0] = xs[::-1]  # stored far-first, so sorting matters
    boxes[:35, 3:5] = [4.0, 2.0]
    boxes[:35, 6] = 0.3
    boxes[35] = [0.5, 0.0, 0, 1, 1, 1, 0]  # pedestrian: not a vehicle
    boxes[36] = [0.0, 33.0, 0, 4, 2, 1, 0]  # vehicle with |y| > 32
    names = ("vehicle",) * 35 + ("pedestrian", "vehicle")
    states, labels = tgt.agent_targets(Annotations(boxes, names, np.zeros((37, 3)), ("t",) * 37))
    assert states.shape == (30, 5) and labels.shape == (30,)
    assert labels.all()
    np.testing.assert_allclose(states[:, 0], np.arange(1, 31))
    np.testing.assert_allclose(states[0], [1.0, 0.0, 0.3, 4.0, 2.0])


def test_agent_targets_zero_padded() -> None:
    states, labels = tgt.agent_targets(Annotations.empty())
    assert not labels.any() and not states.any()


def test_bev_semantic_classes_at_known_pixels(road: MapAPI, frame_at: FrameAt) -> None:
    bev = tgt.bev_semantic_map(frame_at(np.zeros(3)), road)
    assert bev.shape == (128, 256) and bev.dtype == np.uint8

    def at(x: float, y: float) -> int:  # row i <-> x, column j <-> y
        return int(bev[int(x / 0.25), int(y / 0.25 + 128)])

    assert at(30.0, -1.5) == tgt.ROAD
    assert at(30.0, 0.1) == tgt.CENTERLINE  # y = 0 centerline, 2 px
    assert at(30.0, 5.0) == tgt.WALKWAY
    assert at(30.0, -10.0) == tgt.BACKGROUND
    assert at(10.0, -8.0) == tgt.VEHICLE  # box 4 x 2 m at (10, -8)
    assert at(11.8, -8.9) == tgt.VEHICLE and at(12.3, -8.0) != tgt.VEHICLE
    assert at(20.0, 8.0) == tgt.PEDESTRIAN
    assert at(5.0, 3.0) == tgt.STATIC_OBJECT
    assert set(np.unique(bev)) == {0, 1, 2, 3, 4, 5, 6}


def test_bev_semantic_is_in_the_ego_frame(road: MapAPI, frame_at: FrameAt) -> None:
    """The same world seen from an ego rotated by 90 degrees at (100, 50) gives the same raster."""
    pose = np.array([100.0, 50.0, np.pi / 2])
    base = road
    moved = {}
    for name, layer in base.layers.items():
        geoms = shapely.transform(layer.geometry, lambda xy: local_to_global(xy, pose))
        moved[name] = MapLayer(name, layer.fid, geoms)
    rotated = tgt.bev_semantic_map(frame_at(pose), MapAPI(base.name, moved))
    straight = tgt.bev_semantic_map(frame_at(np.zeros(3)), base)
    # integer truncation at pixel borders can differ along a few edges only
    assert np.mean(rotated != straight) < 0.01


def test_bev_semantic_empty_map_has_only_boxes(frame_at: FrameAt) -> None:
    empty = MapAPI("x", {m.LANES: MapLayer.empty(m.LANES)})
    bev = tgt.bev_semantic_map(frame_at(np.zeros(3)), empty)
    assert set(np.unique(bev)) == {0, 4, 5, 6}
