"""The scene preview PNG for a hand-built scene and map."""

from __future__ import annotations

from pathlib import Path

import matplotlib.image
import numpy as np
import shapely

from flowdrive_pipeline.navsim import map_api as layers
from flowdrive_pipeline.navsim.map_api import MapAPI, MapLayer
from flowdrive_pipeline.navsim.scene import Annotations, EgoStatus, Frame, Scene
from flowdrive_pipeline.synth.output.scene_figure import write_scene_preview


def _layer(name: str, fids: list[int], geometries: list[shapely.Geometry]) -> MapLayer:
    return MapLayer(name, np.array(fids, dtype=np.int64), np.array(geometries, dtype=object))


def tiny_map() -> MapAPI:
    """A roadblock into a junction, a connector through it, a crosswalk and a sidewalk."""
    return MapAPI("us-ma-boston", {
        layers.LANE_GROUPS: _layer(layers.LANE_GROUPS, [1, 2], [shapely.box(-60, -3.5, 20, 3.5),
                                                               shapely.box(40, -3.5, 90, 3.5)]),
        layers.INTERSECTIONS: _layer(layers.INTERSECTIONS, [3], [shapely.box(20, -10, 40, 10)]),
        layers.LANE_GROUP_CONNECTORS: _layer(layers.LANE_GROUP_CONNECTORS, [4],
                                             [shapely.box(20, -3.5, 40, 3.5)]),
        layers.LANES: _layer(layers.LANES, [5], [shapely.box(-60, -1.75, 20, 1.75)]),
        layers.BASELINE_PATHS: _layer(layers.BASELINE_PATHS, [6],
                                      [shapely.LineString([(-60, 0), (20, 0)])]),
        layers.LANE_CONNECTORS: _layer(layers.LANE_CONNECTORS, [7],
                                       [shapely.LineString([(20, 0), (40, 0)])]),
        layers.CROSSWALKS: _layer(layers.CROSSWALKS, [8], [shapely.box(16, -3.5, 19, 3.5)]),
        layers.WALKWAYS: _layer(layers.WALKWAYS, [9], [shapely.box(-60, 4, 20, 6)]),
    })


def tiny_scene() -> Scene:
    """4 history + 4 future frames driving along x at 5 m/s, one car and one pedestrian."""
    annotations = Annotations(
        boxes=np.array([[12.0, 0.0, 0.8, 4.5, 1.9, 1.6, 0.0],
                        [15.0, 5.0, 0.9, 0.6, 0.6, 1.8, 1.0]]),
        names=("vehicle", "pedestrian"), velocity_3d=np.zeros((2, 3)), track_tokens=("a", "b"))
    frames = []
    for i in range(8):
        ego = EgoStatus(pose=np.array([-20.0 + 2.5 * i, 0.0, 0.0]), velocity=np.array([5.0, 0.0]),
                        acceleration=np.zeros(2), driving_command=np.array([0, 1, 0, 0]))
        frames.append(Frame(
            token=f"{i:016x}", timestamp=500_000 * i, log_name="log", scene_token="s",
            map_name="us-ma-boston", roadblock_ids=(1, 4, 2), traffic_lights=((7, True),),
            ego=ego, annotations=annotations, lidar_path=None))
    return Scene(token=frames[3].token, log_name="log", map_name="us-ma-boston",
                 data_split="test", frames=tuple(frames))


def test_writes_a_png_with_cameras(tmp_path: Path):
    images = {name: np.full((36, 64, 3), k * 60, np.uint8)
              for k, name in enumerate(("CAM_F0", "CAM_L0", "CAM_R0"))}
    path = tmp_path / "previews" / "scene.png"
    write_scene_preview(path, tiny_scene(), tiny_map(), images)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    picture = matplotlib.image.imread(path)
    assert picture.shape[1] > 2 * picture.shape[0]  # the BEV and three 16:9 images side by side
    assert picture[..., :3].std() > 0.05  # not blank
    assert list(tmp_path.joinpath("previews").iterdir()) == [path]  # no temporary files left


def test_writes_a_png_without_cameras(tmp_path: Path):
    path = tmp_path / "bev.png"
    write_scene_preview(path, tiny_scene(), tiny_map(), {})
    picture = matplotlib.image.imread(path)
    assert picture.shape[0] > 100 and picture.shape[1] > 100
