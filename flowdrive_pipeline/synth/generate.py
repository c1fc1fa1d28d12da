"""The synth stage's per-log work (`stage.run_synth` maps it over the logs): one log's
simulation, sensor files and log pickle, the maps, and the split manifests."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np

from flowdrive_pipeline.navsim.gpkg import write_gpkg, write_map_root
from flowdrive_pipeline.navsim.logs import read_log, write_log
from flowdrive_pipeline.navsim.scene import MAP_LOCATIONS, NUM_FUTURE_FRAMES, NUM_HISTORY_FRAMES
from flowdrive_pipeline.navsim.sensors import write_camera, write_pcd
from flowdrive_pipeline.navsim.splits import SplitSpec, write_workspace_split
from flowdrive_pipeline.synth.map.layers import LOCATION_EPSG
from flowdrive_pipeline.synth.map.roads import MAP_VERSION
from flowdrive_pipeline.synth.map.signals import SignalHead, signal_boxes, signal_heads
from flowdrive_pipeline.synth.map.town import build_network
from flowdrive_pipeline.synth.output.logs import LogIdentity, log_frames
from flowdrive_pipeline.synth.output.tags import log_scene_tags
from flowdrive_pipeline.synth.sensors.rigs import default_camera_rigs, rendered_camera_rigs
from flowdrive_pipeline.synth.traffic.scenarios.state import ScenarioRates
from flowdrive_pipeline.synth.traffic.world import SimRecord, simulate_log
from flowdrive_pipeline.workspace import Workspace

SENSOR_RADIUS = 80.0  # m: agents rendered into cameras and LiDAR
STANDSTILL_SPEED = 0.5  # m/s, as curation/measures.py


@dataclass(frozen=True)
class LogJob:
    root: str  # workspace root
    data_split: str
    ident: LogIdentity
    frames: int
    width: int
    height: int
    cameras: tuple[str, ...]
    lidar: bool
    scenarios: ScenarioRates = ScenarioRates()  # how often interactive scenarios are set up


def simulate_job(job: LogJob) -> SimRecord:
    network = build_network(job.ident.map_location)
    rng = np.random.default_rng([job.ident.seed, job.ident.index])
    return simulate_log(network, rng, job.frames, rates=job.scenarios)


@cache
def _signal_heads(location: str) -> list[SignalHead]:
    return signal_heads(build_network(location))


@cache
def _render_map(location: str) -> Any:
    from flowdrive_pipeline.synth.sensors.camera import build_render_map

    return build_render_map(build_network(location).map_api)


def write_sensors(job: LogJob, record: SimRecord, frames: list[dict[str, Any]]) -> None:
    """Camera JPEGs and LiDAR sweeps of every frame, from the rendering helper's models.

    Without LiDAR every frame still gets a valid empty cloud at its `lidar_path` (navsim reads
    the file whenever a sensor config asks for `lidar_pc`).
    """
    blobs = Workspace.at(job.root).sensor_blobs_dir(job.data_split)
    if not job.cameras and not job.lidar:
        for frame in frames:
            write_pcd(blobs / frame["lidar_path"], np.zeros((0, 6), np.float32))
        return
    from flowdrive_pipeline.synth.sensors.camera import render_camera
    from flowdrive_pipeline.synth.sensors.lidar import cast_lidar

    render_map = _render_map(job.ident.map_location)
    rigs = default_camera_rigs(job.width, job.height)
    rng = np.random.default_rng([job.ident.seed, job.ident.index, 7])
    for frame, snap in zip(frames, record.snapshots, strict=True):
        pose = record.ego_pose[frame["frame_idx"] * 5]
        # Agents and the signal heads showing this frame's lights (sensors only, not `anns`).
        heads, head_names = signal_boxes(_signal_heads(job.ident.map_location), snap.signal_states)
        every = np.concatenate([snap.boxes.reshape(-1, 7), heads])
        every_name = [*snap.names, *head_names]
        near = np.linalg.norm(every[:, :2] - pose[:2], axis=1) < SENSOR_RADIUS
        boxes, names = every[near], [every_name[i] for i in np.flatnonzero(near)]
        for cam in job.cameras:
            image = render_camera(render_map, boxes, names, pose, rigs[cam])
            write_camera(blobs / frame["cams"][cam]["data_path"], image)
        points = np.zeros((0, 6), np.float32)
        if job.lidar:
            # NAVSIM/OpenScene merged clouds are in the ego (rear-axle) frame, not the LiDAR frame
            # (navsim issue #71); lidar2ego in the log only records the roof mount.
            points = cast_lidar(render_map, boxes, pose, rng, names=names, frame="ego")
        write_pcd(blobs / frame["lidar_path"], points)


def generate_log(job: LogJob) -> dict[str, Any]:
    """Simulate, render and write one log; returns its summary (tokens of its frames)."""
    workspace = Workspace.at(job.root)
    path = workspace.logs_dir(job.data_split) / f"{job.ident.log_name}.pkl"
    if path.exists():  # finished by an interrupted run with the same parameters
        done = read_log(path)
        speeds = np.array([np.hypot(*f.ego.velocity) for f in done])
        return {
            "log": job.ident.log_name,
            "split": job.data_split,
            "tokens": [f.token for f in done],
            "scene_tags": log_scene_tags(done, build_network(job.ident.map_location)),
            "lane_changes": 0,
            "moving": float(np.mean(speeds > 0.5)),
            "standstill_scenes": standstill_scenes(speeds),
        }
    record = simulate_job(job)
    network = build_network(job.ident.map_location)
    frames = log_frames(record, network, job.ident,
                        rendered_camera_rigs(job.width, job.height, tuple(job.cameras)))
    write_sensors(job, record, frames)
    write_log(path, frames)
    return {
        "log": job.ident.log_name,
        "split": job.data_split,
        "tokens": [f["token"] for f in frames],
        # tags from the log as written and read back: what the data shows, not what was meant
        "scene_tags": log_scene_tags(read_log(path), network),
        "scenario_events": record.scenario_events,
        "lane_changes": record.lane_changes,
        "moving": float(np.mean(record.ego_speed > 0.5)),
        "standstill_scenes": standstill_scenes(np.array([f["ego_dynamic_state"][0]
                                                         for f in frames])),
    }


def standstill_scenes(frame_speeds: np.ndarray) -> int:
    """Scenes of a log (current frames, as `scene_tokens`) whose ego starts below 0.5 m/s."""
    current = frame_speeds[NUM_HISTORY_FRAMES - 1 : len(frame_speeds) - NUM_FUTURE_FRAMES]
    return int(np.sum(np.abs(current) < STANDSTILL_SPEED))


def write_maps(workspace: Workspace) -> None:
    """All four nuPlan locations: GPKG per location + the version json (nuplan_maps.md)."""
    for location in MAP_LOCATIONS:
        path = workspace.raw_maps / location / MAP_VERSION / "map.gpkg"
        write_gpkg(path, build_network(location).map_api, LOCATION_EPSG[location], MAP_VERSION)
    write_map_root(workspace.raw_maps, dict.fromkeys(MAP_LOCATIONS, MAP_VERSION))


def scene_tokens(frame_tokens: list[str]) -> list[str]:
    """Tokens of every scene of a log (4 history incl. current, 10 future, interval 1)."""
    last = len(frame_tokens) - NUM_FUTURE_FRAMES
    return frame_tokens[NUM_HISTORY_FRAMES - 1 : last]


def write_splits(workspace: Workspace, summaries: list[dict[str, Any]],
                 yaml_only: bool = False) -> dict[str, int]:
    """The uncurated lists `navtrain_all` / `navtest_all` (every scene) and, until `flowdrive
    curate` replaces them with its filters, the same lists as `navtrain` / `navtest`; as
    navsim YAMLs only with `yaml_only` (`--layout navsim`)."""
    counts = {}
    for name, data_split in (("navtrain", "trainval"), ("navtest", "test")):
        chosen = sorted((s for s in summaries if s["split"] == data_split), key=lambda s: s["log"])
        tokens = [t for s in chosen for t in scene_tokens(s["tokens"])]
        logs = tuple(s["log"] for s in chosen)
        for split, description in (
            (f"{name}_all", f"synthetic {name}-like split, uncurated ({len(tokens)} scenes)"),
            (name, f"synthetic {name}-like split, not curated yet ({len(tokens)} scenes; "
                   "`flowdrive curate` filters it)"),
        ):
            spec = SplitSpec(split, data_split, logs, tuple(tokens), description=description)
            write_workspace_split(workspace, spec, yaml_only=yaml_only or None)
        counts[name] = len(tokens)
    return counts
