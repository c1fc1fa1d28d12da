"""A generated world read the way navsim v2.2 and nuplan-devkit read it, without either installed.

Mirrors, call by call: navsim `SceneLoader` / `filter_scenes` (plain `pickle.load` of each log,
windows keyed by `token`, `roadblock_ids` non-empty), `Scene.from_scene_dict_list` (the keys it
indexes, `Path(lidar_path)`), `Cameras.from_camera_dict` (all 8 camera keys, `Image.open` of the
cameras the sensor config names), `Lidar.from_paths` -> nuplan `LidarPointCloud.from_buffer(...,
"pcd")` (`PointCloud.parse_header`, then `to_pcd_bin2` looks fields up by name, `lidar_info`
included), and `NuPlanMap.get_map_object(id, ROADBLOCK)` (string ids against the GPKG fids).
"""

from __future__ import annotations

import io
import pickle
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from flowdrive_pipeline.navsim.scene import CAMERA_NAMES
from flowdrive_pipeline.synth.map.town import build_network
from flowdrive_pipeline.synth.stage import SynthConfig, run_synth
from flowdrive_pipeline.workspace import Workspace

# navsim dataclasses.py Scene.from_scene_dict_list / _build_ego_status / _build_annotations and
# dataloader.py filter_scenes: the frame keys navsim indexes.
NAVSIM_FRAME_KEYS = {
    "token", "timestamp", "log_name", "scene_token", "map_location", "roadblock_ids",
    "traffic_lights", "ego2global_translation", "ego2global_rotation", "ego_dynamic_state",
    "driving_command", "cams", "lidar_path", "anns",
}
CAMERA_KEYS = {"data_path", "sensor2lidar_rotation", "sensor2lidar_translation", "cam_intrinsic",
               "distortion"}
ANNOTATION_KEYS = {"gt_boxes", "gt_names", "gt_velocity_3d", "instance_tokens", "track_tokens"}
NUPLAN_LIDAR_FIELDS = ["x", "y", "z", "intensity", "ring", "lidar_info"]  # to_pcd_bin2


def nuplan_parse_pcd(data: bytes) -> np.ndarray:
    """nuplan-devkit pointcloud.py `PointCloud.parse` + `to_pcd_bin2`, step by step: (6, N)."""
    stream = io.BytesIO(data)
    headers = {}
    while True:
        line = stream.readline().decode("utf8").strip()
        if line.startswith("#"):
            continue
        columns = line.split()
        key = columns[0].lower()
        headers[key] = columns[1:] if len(columns) > 2 else columns[1]
        if key == "data":
            break
    assert set(headers) == {"version", "fields", "size", "type", "count", "width", "height",
                            "viewpoint", "points", "data"}  # PointCloudHeader(**headers)
    sizes, counts = list(map(int, headers["size"])), list(map(int, headers["count"]))
    [int(v) for v in headers["viewpoint"]]  # nuplan parses the viewpoint as ints
    assert all(c == 1 for c in counts) and headers["data"] == "binary"
    assert len(headers["fields"]) == len(sizes) == len(headers["type"]) == len(counts)
    kinds = {"I": "int", "U": "uint", "F": "float"}
    row = np.dtype([(f, getattr(np, kinds[t] + str(s * 8)))
                    for f, t, s in zip(headers["fields"], headers["type"], sizes, strict=True)])
    n = int(headers["points"])
    buffer = stream.read(row.itemsize * n)
    assert len(buffer) == row.itemsize * n, "incomplete pointcloud stream"
    points = np.frombuffer(buffer, row)
    return np.array([np.array(points[f], dtype=np.float32) for f in NUPLAN_LIDAR_FIELDS])


def roadblock_map_ids(location: str) -> set[str]:
    """nuPlan map object ids (strings) of roadblocks and roadblock connectors of a location."""
    api = build_network(location).map_api
    fids = [*api.layer("lane_groups_polygons").fid, *api.layer("lane_group_connectors").fid]
    return {str(int(f)) for f in fids}


def check_navsim_reads(workspace: Workspace, sensor_names: set[str]) -> int:
    """Load every log as navsim does with a sensor config naming `sensor_names`; frames read."""
    read = 0
    for log in sorted(workspace.raw.glob("navsim_logs/*/*.pkl")):
        with open(log, "rb") as f:
            frames = pickle.load(f)  # navsim SceneLoader: a plain unpickle
        blobs = workspace.sensor_blobs_dir(log.parent.name)
        map_ids = roadblock_map_ids(frames[0]["map_location"])
        for frame in frames:
            check_frame(frame, blobs, sensor_names, map_ids)
            read += 1
    return read


def check_frame(frame: dict, blobs: Path, sensor_names: set[str], map_ids: set[str]) -> None:
    assert set(frame) >= NAVSIM_FRAME_KEYS
    assert isinstance(frame["token"], str) and isinstance(frame["timestamp"], int)
    assert frame["roadblock_ids"] and all(isinstance(r, str) for r in frame["roadblock_ids"])
    assert set(frame["roadblock_ids"]) <= map_ids  # get_map_object(id, ROADBLOCK) is not None
    for connector, red in frame["traffic_lights"]:
        assert isinstance(connector, int) and isinstance(red, bool)  # TrafficLightStatusData
    assert np.asarray(frame["ego2global_translation"]).shape == (3,)
    assert np.asarray(frame["ego2global_rotation"], np.float64).shape == (4,)  # Quaternion(*q)
    assert len(frame["ego_dynamic_state"]) == 4 and len(frame["driving_command"]) == 4
    anns = frame["anns"]
    assert set(anns) >= ANNOTATION_KEYS
    n = len(anns["gt_names"])
    assert anns["gt_boxes"].shape == (n, 7) and anns["gt_boxes"].dtype == np.float64
    assert anns["gt_velocity_3d"].shape == (n, 3)
    assert set(frame["cams"]) == set(CAMERA_NAMES)  # Cameras(...) indexes all eight
    for name, cam in frame["cams"].items():
        if not cam:  # not rendered: navsim's empty entry, so no listed path lacks its file
            assert name.lower() not in sensor_names
            continue
        assert set(cam) >= CAMERA_KEYS
        assert (blobs / cam["data_path"]).is_file()  # every camera listed has its JPEG
        assert np.asarray(cam["cam_intrinsic"]).shape == (3, 3)
        assert np.asarray(cam["sensor2lidar_rotation"]).shape == (3, 3)
        assert np.asarray(cam["sensor2lidar_translation"]).shape == (3,)
        if name.lower() in sensor_names:
            image = np.array(Image.open(blobs / cam["data_path"]))
            assert image.ndim == 3 and image.shape[2] == 3 and image.dtype == np.uint8
    lidar = Path(frame["lidar_path"])  # Path(None) would raise TypeError
    assert lidar.suffix == ".pcd"
    cloud = nuplan_parse_pcd((blobs / lidar).read_bytes())
    assert cloud.shape[0] == 6 and cloud.dtype == np.float32


@pytest.fixture(scope="module")
def full_world(tmp_path_factory: pytest.TempPathFactory) -> Workspace:
    """The defaults (all 8 cameras + LiDAR) at a tiny resolution: one log, one scene."""
    workspace = Workspace.at(Path(tmp_path_factory.mktemp("navsim_full")) / "data")
    run_synth(SynthConfig(logs=1, frames_per_log=14, width=48, height=27, workers=1), workspace)
    return workspace


def test_default_world_loads_with_every_sensor(full_world: Workspace) -> None:
    all_sensors = {c.lower() for c in CAMERA_NAMES} | {"lidar_pc"}  # build_all_sensors()
    assert check_navsim_reads(full_world, all_sensors) == 14


def test_default_world_clouds_hold_points(full_world: Workspace) -> None:
    cloud = next(full_world.raw.glob("sensor_blobs/*/*/MergedPointCloud/*.pcd"))
    assert nuplan_parse_pcd(cloud.read_bytes()).shape[1] > 1000


def test_camera_subset_without_lidar_loads_with_a_config_naming_those_cameras(
    tmp_path: Path,
) -> None:
    workspace = Workspace.at(tmp_path / "data")
    config = SynthConfig(logs=1, frames_per_log=14, width=48, height=27,
                         cameras="CAM_F0,CAM_B0", lidar=False, workers=1)
    run_synth(config, workspace)
    assert check_navsim_reads(workspace, {"cam_f0", "cam_b0", "lidar_pc"}) == 14
    with pytest.raises(AssertionError):  # an unrendered camera is listed as {}: no file named
        check_navsim_reads(workspace, {"cam_l0"})
    with open(next(workspace.logs_dir("trainval").glob("*.pkl")), "rb") as f:
        frame = pickle.load(f)[0]
    assert frame["cams"]["CAM_L0"] == {} and frame["cams"]["CAM_F0"]["data_path"]
