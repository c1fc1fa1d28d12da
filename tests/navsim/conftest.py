"""Tiny hand-built NAVSIM inputs: a 12-layer nuPlan map with known ids and topology.

Topology: lane 1 (roadblock 10) -> connector 100 (roadblock connector 20) -> lane 2
(roadblock 11); connector 101 (roadblock connector 21) also leaves lane 1 and ends at lane 3
(roadblock 12). Connector 100 is governed by stop lines 300 and 301.
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from flowdrive_pipeline.navsim import map_api as m
from flowdrive_pipeline.navsim.map_api import MapAPI, MapLayer


def _layer(name: str, fids: list[int], geoms: list[shapely.Geometry], **attrs: list) -> MapLayer:
    arrays = {
        k: np.asarray(v) if not any(x is None for x in v) else np.array(v, dtype=object)
        for k, v in attrs.items()
    }
    return MapLayer(name, np.array(fids, np.int64), np.array(geoms, dtype=object), arrays)


def _line(*xy: tuple[float, float]) -> shapely.LineString:
    return shapely.LineString(xy)


def build_tiny_map() -> MapAPI:
    box = shapely.box
    nan = float("nan")
    layers = [
        _layer(
            m.LANES,
            [1, 2, 3],
            [box(0, 0, 50, 4), box(60, 0, 110, 4), box(50, 20, 54, 70)],
            lane_fid=[1, 2, 3],
            lane_group_fid=[10, 11, 12],
            lane_index=[0, 0, 0],
            speed_limit_mps=[15.0, nan, 10.0],
            left_boundary_fid=[200, 202, 204],
            right_boundary_fid=[201, 203, 205],
        ),
        _layer(
            m.LANE_GROUPS, [10, 11, 12], [box(0, 0, 50, 4), box(60, 0, 110, 4), box(50, 20, 54, 70)]
        ),
        _layer(
            m.LANE_CONNECTORS,
            [100, 101],
            [_line((50, 2), (60, 2)), _line((50, 2), (52, 20))],
            exit_lane_fid=[1, 1],
            entry_lane_fid=[2, 3],
            lane_group_connector_fid=[20, 21],
            speed_limit_mps=[10.0, 8.0],
            traffic_light_stop_line_fids=["300,301", ""],
        ),
        _layer(
            m.LANE_CONNECTOR_POLYGONS,
            [500, 501],
            [box(50, 0, 60, 4), box(50, 0, 54, 20)],
            lane_connector_fid=[100, 101],
            left_boundary_fid=[206, 208],
            right_boundary_fid=[207, 209],
        ),
        _layer(
            m.LANE_GROUP_CONNECTORS,
            [20, 21],
            [box(50, 0, 60, 4), box(50, 0, 54, 20)],
            from_lane_group_fid=[10, 10],
            to_lane_group_fid=[11, 12],
            intersection_fid=[30, 30],
        ),
        _layer(
            m.BASELINE_PATHS,
            [1000, 1001, 1002, 1003, 1004],
            [
                _line((0, 2), (50, 2)),
                _line((60, 2), (110, 2)),
                _line((52, 20), (52, 70)),
                _line((50, 2), (55, 2), (60, 2)),
                _line((50, 2), (52, 20)),
            ],
            lane_fid=[1.0, 2.0, 3.0, nan, nan],
            lane_connector_fid=[nan, nan, nan, 100.0, 101.0],
        ),
        _layer(
            m.BOUNDARIES,
            [200, 201],
            [_line((0, 4), (50, 4)), _line((0, 0), (50, 0))],
            boundary_type_fid=[2, 2],
        ),
        _layer(m.INTERSECTIONS, [30], [box(50, 0, 60, 20)], intersection_type_fid=[1]),
        _layer(m.STOP_POLYGONS, [], [], stop_polygon_type_fid=np.zeros(0, np.int64)),
        _layer(m.CROSSWALKS, [40], [box(45, 0, 48, 4)], creator_id=[None]),
        _layer(m.WALKWAYS, [41], [box(0, 4, 50, 6)], surface=["concrete"]),
        _layer(m.CARPARK_AREAS, [42], [box(0, 10, 20, 20)]),
    ]
    return MapAPI("us-nv-las-vegas-strip", {layer.name: layer for layer in layers})


@pytest.fixture
def tiny_map() -> MapAPI:
    return build_tiny_map()


def make_log_frames(
    n: int = 20,
    log_name: str = "2021.05.12.22.00.38_veh-35_01008_01518",
    map_location: str = "las_vegas",
    heading: float = 0.3,
    step_m: float = 2.0,
    no_route: tuple[int, ...] = (),
    t0_us: int = 1_620_857_000_000_000,
) -> list[dict]:
    """An OpenScene-style log: the ego drives straight along `heading`, `step_m` per 0.5 s frame.

    Frame i: token f"{i:016x}", timestamp t0 + i * 0.5 s, pose (10, 20) + i * step_m * (cos, sin).
    Frames listed in `no_route` have empty roadblock_ids.
    """
    frames = []
    direction = np.array([np.cos(heading), np.sin(heading)])
    for i in range(n):
        xy = np.array([10.0, 20.0]) + i * step_m * direction
        frames.append({
            "token": f"{i:016x}",
            "frame_idx": i,
            "timestamp": t0_us + i * 500_000,
            "log_name": log_name,
            "log_token": "feedc0de" * 2,
            "scene_token": f"scene{i // 10}",
            "map_location": map_location,
            "roadblock_ids": [] if i in no_route else ["10", "20", "11"],
            "traffic_lights": [(100, i % 2 == 0)],
            "ego2global_translation": np.array([xy[0], xy[1], 0.5]),
            "ego2global_rotation": np.array([np.cos(heading / 2), 0.0, 0.0, np.sin(heading / 2)]),
            "ego_dynamic_state": [step_m / 0.5, 0.0, 0.1, 0.0],
            "driving_command": np.array([0, 1, 0, 0]),
            "lidar_path": f"{log_name}/MergedPointCloud/{i:016x}.pcd",
            "lidar2ego_translation": np.array([1.5, 0.0, 1.8]),
            "lidar2ego_rotation": np.array([1.0, 0.0, 0.0, 0.0]),
            "cams": {
                "CAM_F0": {
                    "data_path": f"{log_name}/CAM_F0/{i:016x}.jpg",
                    "sensor2lidar_rotation": np.eye(3),
                    "sensor2lidar_translation": np.zeros(3),
                    "cam_intrinsic": np.array([[1000.0, 0, 960], [0, 1000, 540], [0, 0, 1]]),
                    "distortion": np.zeros(5),
                }
            },
            "anns": {
                "gt_boxes": np.array([[5.0, 0.0, 0.0, 4.5, 2.0, 1.6, 0.0]]),
                "gt_names": ["vehicle"],
                "gt_velocity_3d": np.array([[1.0, 0.0, 0.0]]),
                "instance_tokens": ["inst0"],
                "track_tokens": ["track0"],
            },
        })
    return frames
