"""A hand-built route for the fields tests: lane 1 (x 0..50, y 0) -> connector 100 (to (60, 4))
-> lane 2 (x 60..110, y 4), plus an off-route lane 3 (y -20); ego at (50, 2) heading 0."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely

from flowdrive_pipeline.navsim import map_api as m
from flowdrive_pipeline.navsim.map_api import MapAPI, MapLayer
from flowdrive_pipeline.navsim.scene import Annotations, EgoStatus, Frame, Scene

MAP_NAME = "us-ma-boston"
EGO = np.array([50.0, 2.0, 0.0])
CONNECTOR_LENGTH = math.hypot(10.0, 4.0)
AGENTS = np.array([[10.0, 3.0], [-5.0, -8.0], [20.0, 15.0]])  # ego frame; the 4th box is the ego


def _layer(name: str, fids: list[int], geoms: list[shapely.Geometry], **cols: list) -> MapLayer:
    return MapLayer(name, np.array(fids, np.int64), np.array(geoms, dtype=object),
                    {k: np.array(v, dtype=float) for k, v in cols.items()})


def route_map() -> MapAPI:
    nan = float("nan")
    l1 = shapely.LineString([(0, 0), (50, 0)])
    c100 = shapely.LineString([(50, 0), (60, 4)])
    l2 = shapely.LineString([(60, 4), (110, 4)])
    l3 = shapely.LineString([(0, -20), (110, -20)])
    return MapAPI(MAP_NAME, {
        m.LANES: _layer(m.LANES, [1, 2, 3], [g.buffer(2) for g in (l1, l2, l3)],
                        lane_fid=[1, 2, 3], lane_group_fid=[10, 11, 12]),
        m.LANE_CONNECTORS: _layer(m.LANE_CONNECTORS, [100], [c100], exit_lane_fid=[1],
                                  entry_lane_fid=[2], lane_group_connector_fid=[20]),
        m.BASELINE_PATHS: _layer(m.BASELINE_PATHS, [501, 502, 503, 504], [l1, l2, l3, c100],
                                 lane_fid=[1, 2, 3, nan], lane_connector_fid=[nan, nan, nan, 100]),
    })


def route_scene(roadblocks: tuple[int, ...] = (10, 20, 11)) -> Scene:
    boxes = np.zeros((4, 7))
    boxes[:3, :2] = AGENTS
    boxes[:, 3:5] = [4.0, 2.0]
    ann = Annotations(boxes, ("vehicle", "pedestrian", "traffic_cone", "ego"), np.zeros((4, 3)),
                      ("a", "b", "c", "e"))
    frames = []
    for k in range(14):
        pose = EGO + np.array([2.5 * (k - 3), 0.0, 0.0])
        ego = EgoStatus(pose, np.array([5.0, 0.0]), np.zeros(2), np.array([0.0, 1.0, 0.0, 0.0]))
        frames.append(Frame(f"tok-{k:02d}", 500_000 * k, "log", "scene", MAP_NAME, roadblocks, (),
                            ego, ann, None))
    return Scene(frames[3].token, "log", MAP_NAME, "trainval", tuple(frames))


@pytest.fixture
def route() -> tuple[Scene, MapAPI]:
    return route_scene(), route_map()
