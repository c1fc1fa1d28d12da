"""Write a synthetic world in the NAVSIM layout: maps, logs, sensor blobs, splits, manifest.

    summary = generate_world(Workspace.at("data"), SynthConfig(logs=8, seed=0))

Logs are work items on a process pool (`parallel.run_items`); each writes its sensor files, then
its log pickle last, so an existing pickle marks a finished log and an interrupted run resumes.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from flowdrive_pipeline import atomic
from flowdrive_pipeline.config import as_params
from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.manifest import Manifest, is_up_to_date, read_manifest
from flowdrive_pipeline.navsim.gpkg import write_gpkg, write_map_root
from flowdrive_pipeline.navsim.logs import read_log, write_log
from flowdrive_pipeline.navsim.scenarios import write_scenario_tags
from flowdrive_pipeline.navsim.scene import MAP_LOCATIONS, NUM_FUTURE_FRAMES, NUM_HISTORY_FRAMES
from flowdrive_pipeline.navsim.sensors import write_camera, write_pcd
from flowdrive_pipeline.navsim.splits import SplitSpec, workspace_split_path, write_split
from flowdrive_pipeline.parallel import check_failure_rate, run_items
from flowdrive_pipeline.synth.config import SynthConfig
from flowdrive_pipeline.synth.logs import LogIdentity, log_frames
from flowdrive_pipeline.synth.map_layers import LOCATION_EPSG
from flowdrive_pipeline.synth.rigs import default_camera_rigs
from flowdrive_pipeline.synth.roads import MAP_VERSION, build_network
from flowdrive_pipeline.synth.tags import TAGS, log_scene_tags
from flowdrive_pipeline.synth.world import SimRecord, simulate_log
from flowdrive_pipeline.workspace import Workspace

STAGE = "synth"
BUILDER_VERSION = "2"  # bump when the generated world changes for the same parameters
PENDING = ".synth_pending.json"
SENSOR_RADIUS = 80.0  # m: agents rendered into cameras and LiDAR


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


def log_jobs(workspace: Workspace, config: SynthConfig) -> list[LogJob]:
    """One job per log: maps round-robin over the locations, the last logs in `test`."""
    n_test = int(round(config.logs * config.test_fraction))
    if config.test_fraction > 0 and config.logs >= 2:
        n_test = max(n_test, 1)
    jobs = []
    for k in range(config.logs):
        split = "test" if k >= config.logs - n_test else "trainval"
        location = MAP_LOCATIONS[k % len(MAP_LOCATIONS)]
        ident = LogIdentity(f"synth-s{config.seed}-{k:04d}", location, config.seed, k)
        jobs.append(
            LogJob(
                str(workspace.root),
                split,
                ident,
                config.frames_per_log,
                config.width,
                config.height,
                config.camera_list,
                config.lidar,
            )
        )
    return jobs


def simulate_job(job: LogJob) -> SimRecord:
    network = build_network(job.ident.map_location)
    rng = np.random.default_rng([job.ident.seed, job.ident.index])
    return simulate_log(network, rng, job.frames)


@cache
def _render_map(location: str) -> Any:
    from flowdrive_pipeline.synth.camera import build_render_map

    return build_render_map(build_network(location).map_api)


def write_sensors(job: LogJob, record: SimRecord, frames: list[dict[str, Any]]) -> None:
    """Camera JPEGs and LiDAR sweeps of every frame, from the rendering helper's models."""
    if not job.cameras and not job.lidar:
        return
    from flowdrive_pipeline.synth.camera import render_camera
    from flowdrive_pipeline.synth.lidar import cast_lidar

    blobs = Workspace.at(job.root).sensor_blobs_dir(job.data_split)
    render_map = _render_map(job.ident.map_location)
    rigs = default_camera_rigs(job.width, job.height)
    rng = np.random.default_rng([job.ident.seed, job.ident.index, 7])
    for frame, snap in zip(frames, record.snapshots, strict=True):
        pose = record.ego_pose[frame["frame_idx"] * 5]
        near = np.linalg.norm(snap.boxes[:, :2] - pose[:2], axis=1) < SENSOR_RADIUS
        boxes, names = snap.boxes[near], [snap.names[i] for i in np.flatnonzero(near)]
        for cam in job.cameras:
            image = render_camera(render_map, boxes, names, pose, rigs[cam])
            write_camera(blobs / frame["cams"][cam]["data_path"], image)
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
        return {
            "log": job.ident.log_name,
            "split": job.data_split,
            "tokens": [f.token for f in done],
            "scene_tags": log_scene_tags(done, build_network(job.ident.map_location)),
            "lane_changes": 0,
            "moving": float(np.mean([np.hypot(*f.ego.velocity) > 0.5 for f in done])),
        }
    record = simulate_job(job)
    network = build_network(job.ident.map_location)
    frames = log_frames(
        record, network, job.ident, default_camera_rigs(job.width, job.height), job.lidar
    )
    write_sensors(job, record, frames)
    write_log(path, frames)
    return {
        "log": job.ident.log_name,
        "split": job.data_split,
        "tokens": [f["token"] for f in frames],
        # tags from the log as written and read back: what the data shows, not what was meant
        "scene_tags": log_scene_tags(read_log(path), network),
        "lane_changes": record.lane_changes,
        "moving": float(np.mean(record.ego_speed > 0.5)),
    }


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


def write_splits(workspace: Workspace, summaries: list[dict[str, Any]]) -> dict[str, int]:
    counts = {}
    for name, data_split in (("navtrain", "trainval"), ("navtest", "test")):
        chosen = sorted((s for s in summaries if s["split"] == data_split), key=lambda s: s["log"])
        tokens = [t for s in chosen for t in scene_tokens(s["tokens"])]
        spec = SplitSpec(
            name,
            data_split,
            tuple(s["log"] for s in chosen),
            tuple(tokens),
            description=f"synthetic {name}-like split ({len(tokens)} scenes)",
        )
        write_split(workspace_split_path(workspace, name), spec)
        counts[name] = len(tokens)
    return counts


def tag_counts(summaries: list[dict[str, Any]]) -> dict[str, dict[str, int]]:
    """Scenes per scenario tag, per data split (`trainval`, `test`), and scenes per split."""
    out: dict[str, dict[str, int]] = {}
    for s in summaries:
        counts = out.setdefault(s["split"], {"scenes": 0, **dict.fromkeys(TAGS, 0)})
        for tags in s["scene_tags"].values():
            counts["scenes"] += 1
            for tag in tags:
                counts[tag] += 1
    return out


def expected_manifest(config: SynthConfig) -> Manifest:
    params = as_params(config)
    for key in ("workers", "preview", "max_failure_rate"):  # do not change the world
        params.pop(key)
    return Manifest(STAGE, params, builder_version=BUILDER_VERSION)


def _prepare(workspace: Workspace, expected: Manifest) -> None:
    """Start clean unless an interrupted run with the same parameters can be resumed."""
    pending = workspace.raw / PENDING
    old = read_manifest(workspace.raw)
    ours = (old is not None and old.stage == STAGE) or pending.exists()
    if not ours and any((workspace.raw / sub).exists() for sub in ("navsim_logs", "sensor_blobs")):
        raise DataError(
            workspace.raw,
            "holds NAVSIM data not written by `flowdrive synth`; "
            "refusing to overwrite it (use another --workspace)",
        )
    resumable = pending.exists() and pending.read_text().strip() == expected.fingerprint
    if old is not None or not resumable:
        for sub in ("navsim_logs", "sensor_blobs", "splits", "previews"):
            shutil.rmtree(workspace.raw / sub, ignore_errors=True)
        (workspace.raw / "manifest.json").unlink(missing_ok=True)
    atomic.write_text(pending, expected.fingerprint + "\n")


def generate_world(workspace: Workspace, config: SynthConfig) -> Manifest:
    """The whole world; skipped when `raw/manifest.json` was made with the same parameters."""
    expected = expected_manifest(config)
    if is_up_to_date(workspace.raw, expected):
        return read_manifest(workspace.raw) or expected
    _prepare(workspace, expected)
    write_maps(workspace)
    jobs = log_jobs(workspace, config)
    summaries, failures = [], {}
    for outcome in run_items(generate_log, jobs, workers=config.workers or None, desc="synth logs"):
        if outcome.ok:
            summaries.append(outcome.value)
        else:
            failures[outcome.item.ident.log_name] = outcome.error
    check_failure_rate(STAGE, failures, len(jobs), config.max_failure_rate)
    counts = write_splits(workspace, summaries)
    scene_tags = {tok: tags for s in summaries for tok, tags in s["scene_tags"].items()}
    write_scenario_tags(workspace, scene_tags)
    expected.counts = {
        "logs": len(summaries),
        "frames": sum(len(s["tokens"]) for s in summaries),
        "lane_changes": sum(s["lane_changes"] for s in summaries),
        **counts,
    }
    expected.failures = failures
    expected.extra = {
        "map_version": MAP_VERSION,
        "locations": list(MAP_LOCATIONS),
        "moving_fraction": float(np.mean([s["moving"] for s in summaries] or [0.0])),
        "scenario_tags": tag_counts(summaries),
    }
    expected.write(workspace.raw)
    (workspace.raw / PENDING).unlink(missing_ok=True)
    return expected


def remove_world(workspace: Workspace) -> None:
    shutil.rmtree(Path(workspace.raw), ignore_errors=True)
