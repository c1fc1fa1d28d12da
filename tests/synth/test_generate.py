"""`synth` end to end: the NAVSIM layout, every OpenScene key, and a lossless read-back."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest

from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.geometry import local_to_global
from flowdrive_pipeline.navsim.gpkg import map_gpkg_path, read_gpkg, read_map_versions
from flowdrive_pipeline.navsim.logs import read_log
from flowdrive_pipeline.navsim.scene import CAMERA_NAMES, MAP_LOCATIONS
from flowdrive_pipeline.navsim.splits import load_scenes
from flowdrive_pipeline.synth.generate import scene_tokens, simulate_job
from flowdrive_pipeline.synth.map.roads import MAP_VERSION
from flowdrive_pipeline.synth.map.town import build_network
from flowdrive_pipeline.synth.stage import SynthConfig, log_jobs, run_synth
from flowdrive_pipeline.workspace import Workspace

from .conftest import SCENES_PER_LOG, WORLD

OPENSCENE_KEYS = {
    "token",
    "frame_idx",
    "timestamp",
    "log_name",
    "log_token",
    "scene_name",
    "scene_token",
    "map_location",
    "vehicle_name",
    "sample_prev",
    "sample_next",
    "roadblock_ids",
    "traffic_lights",
    "ego2global_translation",
    "ego2global_rotation",
    "ego2global",
    "lidar2ego",
    "lidar2global",
    "lidar2ego_translation",
    "lidar2ego_rotation",
    "lidar2global_translation",
    "lidar2global_rotation",
    "ego_dynamic_state",
    "driving_command",
    "can_bus",
    "lidar_path",
    "cams",
    "anns",
    "occ_gt_final_path",
    "flow_gt_final_path",
}


def _raw_logs(workspace: Workspace) -> list[list[dict]]:
    paths = sorted(workspace.raw.glob("navsim_logs/*/*.pkl"))
    return [pickle.loads(p.read_bytes()) for p in paths]


def test_layout_maps_and_splits(metric_world: Workspace) -> None:
    assert read_map_versions(metric_world.raw_maps) == dict.fromkeys(MAP_LOCATIONS, MAP_VERSION)
    for location in MAP_LOCATIONS:
        api = read_gpkg(map_gpkg_path(metric_world.raw_maps, location))
        ours = build_network(location).map_api
        for name, layer in ours.layers.items():  # ids and attributes survive the GPKG
            assert np.array_equal(api.layer(name).fid, layer.fid), name
    logs = sorted(p.stem for p in metric_world.raw.glob("navsim_logs/*/*.pkl"))
    assert len(logs) == WORLD.logs
    assert len(list(metric_world.logs_dir("test").glob("*.pkl"))) == 2
    manifest = json.loads((metric_world.raw / "manifest.json").read_text())
    assert (
        manifest["counts"]["navtrain"] + manifest["counts"]["navtest"]
        == WORLD.logs * SCENES_PER_LOG
    )


def test_every_openscene_key_with_sane_values(metric_world: Workspace) -> None:
    for frames in _raw_logs(metric_world):
        assert len(frames) == WORLD.frames_per_log
        for k, frame in enumerate(frames):
            assert set(frame) == OPENSCENE_KEYS
            assert len(frame["token"]) == 16 and int(frame["token"], 16) >= 0
            assert frame["frame_idx"] == k
            assert frame["sample_prev"] == (frames[k - 1]["token"] if k else None)
            assert frame["map_location"] in MAP_LOCATIONS
            assert set(frame["cams"]) == set(CAMERA_NAMES)
            assert frame["lidar_path"].endswith(".pcd")  # an empty cloud with --no-lidar
            assert frame["roadblock_ids"] and all(  # nuPlan map ids are strings
                isinstance(r, str) and r.isdigit() for r in frame["roadblock_ids"]
            )
            assert sum(frame["driving_command"]) == 1
            anns = frame["anns"]
            n = len(anns["gt_names"])
            assert anns["gt_boxes"].shape == (n, 7) and anns["gt_velocity_3d"].shape == (n, 3)
            assert len(anns["track_tokens"]) == n and len(anns["instance_tokens"]) == n
        steps = np.diff([f["timestamp"] for f in frames])
        assert np.all(steps == 500_000)


def test_read_back_round_trips_poses_boxes_lights(metric_world: Workspace) -> None:
    scenes = load_scenes(metric_world, "navtrain", progress=False)
    scenes += load_scenes(metric_world, "navtest", progress=False)
    assert len(scenes) == WORLD.logs * SCENES_PER_LOG
    raw = {f["token"]: f for frames in _raw_logs(metric_world) for f in frames}
    api = {loc: build_network(loc).map_api for loc in MAP_LOCATIONS}
    for scene in scenes[::9]:
        frame = scene.current
        src = raw[frame.token]
        assert np.allclose(frame.ego.pose[:2], src["ego2global_translation"][:2])
        assert np.allclose(frame.annotations.boxes, src["anns"]["gt_boxes"])
        assert frame.traffic_lights == tuple(src["traffic_lights"])
        lanes_and_connectors = set(api[scene.map_name].layer("lane_connectors").fid.tolist())
        assert {c for c, _ in frame.traffic_lights} <= lanes_and_connectors
        blocks = set(api[scene.map_name].layer("lane_groups_polygons").fid.tolist())
        blocks |= set(api[scene.map_name].layer("lane_group_connectors").fid.tolist())
        assert set(frame.roadblock_ids) <= blocks
        # the ego starts the route: its current roadblock is the first route id
        assert frame.roadblock_ids[0] in blocks


def test_track_tokens_are_stable_and_boxes_move_with_their_velocity(
    metric_world: Workspace,
) -> None:
    frames = read_log(sorted(metric_world.logs_dir("trainval").glob("*.pkl"))[0])
    a, b = frames[10], frames[11]
    common = set(a.annotations.track_tokens) & set(b.annotations.track_tokens)
    assert len(common) >= 3
    glob_a = local_to_global(a.annotations.boxes[:, [0, 1, 6]], a.ego.pose)
    glob_b = local_to_global(b.annotations.boxes[:, [0, 1, 6]], b.ego.pose)
    for tok in common:
        ia, ib = a.annotations.track_tokens.index(tok), b.annotations.track_tokens.index(tok)
        speed = np.hypot(*a.annotations.velocity_3d[ia, :2])
        moved = np.linalg.norm(glob_b[ib, :2] - glob_a[ia, :2])
        assert moved <= speed * 0.5 + 1.0  # (speed may rise within 0.5 s: slack 1 m)


def test_scene_tokens_need_history_and_future() -> None:
    tokens = [f"t{i}" for i in range(20)]
    assert scene_tokens(tokens) == tokens[3:10]


def test_same_seed_same_world_other_seed_other_world(tmp_path) -> None:
    config = SynthConfig(logs=1, seed=3, frames_per_log=14, cameras="", lidar=False)
    job = log_jobs(Workspace.at(tmp_path), config)[0]
    first, again = simulate_job(job), simulate_job(job)
    assert np.array_equal(first.ego_pose, again.ego_pose)
    assert np.array_equal(first.snapshots[-1].boxes, again.snapshots[-1].boxes)
    other = simulate_job(
        log_jobs(Workspace.at(tmp_path), SynthConfig(logs=1, seed=4, frames_per_log=14))[0]
    )
    assert not np.array_equal(first.ego_pose, other.ego_pose)


def test_a_log_does_not_depend_on_logs_simulated_before_it(tmp_path) -> None:
    """Workers simulate many logs (of different maps) in one process: no state may leak."""
    from flowdrive_pipeline.synth.traffic import following

    jobs = log_jobs(Workspace.at(tmp_path), SynthConfig(logs=2, seed=5, frames_per_log=14))
    following._CURVE_CACHE.clear()
    fresh = simulate_job(jobs[1])
    simulate_job(jobs[0])  # another map with overlapping ids
    assert np.array_equal(simulate_job(jobs[1]).ego_pose, fresh.ego_pose)
    following._CURVE_CACHE.clear()
    simulate_job(jobs[0])
    assert np.array_equal(simulate_job(jobs[1]).ego_pose, fresh.ego_pose)


def test_synth_is_idempotent_and_reruns_on_new_parameters(tmp_path) -> None:
    workspace = Workspace.at(tmp_path / "data")
    config = SynthConfig(logs=1, seed=1, frames_per_log=14, cameras="", lidar=False, workers=1)
    made = run_synth(config, workspace)
    log = next(workspace.raw.glob("navsim_logs/*/*.pkl"))
    mtime = log.stat().st_mtime_ns
    assert run_synth(config, workspace).fingerprint == made.fingerprint
    assert log.stat().st_mtime_ns == mtime  # skipped
    config.seed = 2
    run_synth(config, workspace)
    assert not log.exists()  # the old world is replaced, never mixed
    assert len(list(workspace.raw.glob("navsim_logs/*/*.pkl"))) == 1


def test_synth_never_overwrites_data_it_did_not_write(tmp_path) -> None:
    workspace = Workspace.at(tmp_path / "data")
    real_log = workspace.logs_dir("trainval") / "2021.05.12.22.00.38_veh-35_01008_01518.pkl"
    real_log.parent.mkdir(parents=True)
    real_log.write_bytes(b"real data")
    with pytest.raises(DataError, match="not written by `flowdrive synth`"):
        run_synth(SynthConfig(logs=1, frames_per_log=14, cameras="", lidar=False), workspace)
    assert real_log.read_bytes() == b"real data"


@pytest.mark.slow
def test_sensors_are_written_where_the_log_points(tmp_path) -> None:
    pytest.importorskip("flowdrive_pipeline.synth.sensors.camera")
    from flowdrive_pipeline.navsim.sensors import read_camera, read_pcd

    workspace = Workspace.at(tmp_path / "data")
    config = SynthConfig(
        logs=1,
        seed=0,
        frames_per_log=14,
        width=64,
        height=36,
        workers=1,
        cameras="CAM_F0",
        test_fraction=0.0,
    )
    run_synth(config, workspace)
    frame = read_log(next(workspace.logs_dir("trainval").glob("*.pkl")))[5]
    blobs = workspace.sensor_blobs_dir("trainval")
    assert read_camera(blobs / frame.cameras["CAM_F0"].data_path).shape == (36, 64, 3)
    assert "CAM_B0" not in frame.cameras  # not rendered: listed as {} (no path, no file)
    points = read_pcd(blobs / frame.lidar_path)
    assert points.shape[0] == 6 and points.shape[1] > 100
