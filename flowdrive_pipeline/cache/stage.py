"""`flowdrive cache`: scenes of a split -> sharded zarr features/targets + metric cache.

    result = run_cache(CacheConfig(split="navtrain"), Workspace.at("data"))

Resumable: `progress.json` holds the fingerprint of the work being done; a restarted run with the
same fingerprint computes only the rows `valid.npy` does not mark, any other fingerprint starts
afresh. `manifest.json` is written last, so its presence means the cache is complete.

Changed inputs are picked up: the size and mtime of every sensor file a sample reads are recorded
per row (`sensors.json`), and a row whose files changed is computed again; failed scenes are
retried on every run; `force=True` starts afresh. One run at a time per split (`.lock`).
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flowdrive_pipeline import atomic
from flowdrive_pipeline.cache.builder import BUILDER_VERSION, CAMERAS, SampleBuilder, sample_parts
from flowdrive_pipeline.cache.store import FEATURES, SCENES, TARGETS, CacheStore
from flowdrive_pipeline.config import as_params, check_numbers
from flowdrive_pipeline.errors import ConfigError, StageFailed
from flowdrive_pipeline.locking import store_lock
from flowdrive_pipeline.manifest import MANIFEST_NAME, Manifest, read_manifest, stable_hash
from flowdrive_pipeline.metric_cache import METRIC_CACHE_VERSION
from flowdrive_pipeline.metric_cache.pdm_closed import REFERENCES
from flowdrive_pipeline.navsim.fingerprint import file_stat, inputs_fingerprint
from flowdrive_pipeline.navsim.maps import require_maps
from flowdrive_pipeline.navsim.scene import Scene
from flowdrive_pipeline.navsim.scene_refs import (
    RowBatcher,
    SceneRef,
    held_batcher,
    index_split,
    row_batcher,
)
from flowdrive_pipeline.navsim.splits import load_split
from flowdrive_pipeline.runner import RUNNER_PARAMS, RunnerConfig
from flowdrive_pipeline.storage.image_codec import CAMERA_CODECS, camera_codec, check_format
from flowdrive_pipeline.storage.rows import PROGRESS, fill_rows, resume_or_reset
from flowdrive_pipeline.workspace import Workspace

# Entries of the cache folder this stage owns (deleted when the work starts afresh).
SENSOR_STAMPS = "sensors.json"  # row -> stamp of the sensor files its sample was built from
OWNED = (FEATURES, TARGETS, "metric", SCENES, MANIFEST_NAME, SENSOR_STAMPS)
# Parameters that change how the work runs, not what it produces (kept out of the fingerprint).
RUNTIME_PARAMS = (*RUNNER_PARAMS, "flush_every")


@dataclass
class CacheConfig(RunnerConfig):
    """Defaults: stages/cache.toml [params] (runner fields: runner.RunnerConfig)."""

    split: str = "navtrain"  # split manifest name under manifests/splits/
    shard_size: int = 1024  # samples per shard file of the large arrays (small ones: 8x)
    camera_codec: str = "webp-lossless"  # webp-lossless (bit-exact), jpeg (lossy) or zstd
    camera_level: int = 0  # webp-lossless: effort 0-6; jpeg: quality 1-100; zstd: 1-22
    flush_every: int = 256  # samples buffered per flush (arrays, one metric shard, valid mask)
    metric_cache: bool = True  # also build the per-scene metric cache for `evaluate`
    reference: str = "navsim"  # metric-cache PDM-Closed: navsim (exact) or ours (a deviation)

    def validate(self) -> None:
        self.validate_runner("cache")
        check_numbers(self, "cache", positive=("shard_size", "flush_every"))
        try:
            check_format(self.camera_codec, self.camera_level, CAMERA_CODECS)
        except ValueError as error:
            raise ConfigError(f"cache: camera_codec/camera_level: {error}") from None
        if self.reference not in REFERENCES:
            raise ConfigError(f"cache: reference must be one of {', '.join(REFERENCES)}")


@dataclass
class CacheResult:
    manifest: Manifest
    skipped: bool  # the cache was already up to date
    computed: int = 0  # samples computed by this run
    failures: dict[str, str] = field(default_factory=dict)


def sensor_stamp(workspace: Workspace, scene: Scene) -> str:
    """Hash of the size/mtime of the current frame's camera and LiDAR files (what
    `build_features` reads): a replaced or repaired sensor file changes it."""
    blobs = workspace.sensor_blobs_dir(scene.data_split)
    frame = scene.current
    paths = [frame.cameras[c].data_path for c in CAMERAS if c in frame.cameras]
    paths += [frame.lidar_path] if frame.lidar_path is not None else []
    return stable_hash([file_stat(blobs / p) for p in paths], 16)


@dataclass(frozen=True)
class SensorStamp:
    """Picklable `sensor_stamp` of one workspace, taken where a log is read (`index_split`)."""

    workspace: Workspace

    def __call__(self, scene: Scene) -> str:
        return sensor_stamp(self.workspace, scene)


def invalidate_changed(store: CacheStore, folder: Path, stamps: list[str]) -> int:
    """Mark rows whose sensor stamp differs from the recorded one as not valid (they are
    computed again), then record the current stamps. Returns the number of rows invalidated."""
    path = folder / SENSOR_STAMPS
    old = json.loads(path.read_text()) if path.exists() else None
    valid = store.valid()
    changed = np.zeros(len(stamps), bool)
    if isinstance(old, list) and len(old) == len(stamps):
        changed = np.asarray([a != b for a, b in zip(old, stamps, strict=True)]) & valid
    if changed.any():
        store.write_valid(valid & ~changed)  # first: a crash after this still recomputes them
    atomic.write_json(path, stamps)
    return int(changed.sum())


def expected_manifest(config: CacheConfig, workspace: Workspace,
                      scenes: Sequence[SceneRef]) -> Manifest:
    params = {k: v for k, v in as_params(config).items() if k not in RUNTIME_PARAMS}
    # the features' version, and the metric cache's when this stage builds it
    version = BUILDER_VERSION + (f"+{METRIC_CACHE_VERSION}" if config.metric_cache else "")
    return Manifest(stage="cache", params=params, inputs=inputs_fingerprint(workspace, scenes),
                    builder_version=version)


@dataclass(frozen=True)
class CachePlan:
    """The split's scenes as refs (row i = `refs[i]`) and how workers get a run of rows."""

    refs: list[SceneRef]
    batches: RowBatcher
    load_failures: dict[str, str]  # scenes of unreadable logs (they have no row)


def plan_cache(config: CacheConfig, workspace: Workspace, scenes: list[Scene] | None,
               progress: bool) -> CachePlan:
    """The split read log by log into refs (each log on a worker, its sensor files stamped
    there): the parent never holds the split's parsed scenes. Given `scenes` (made in memory),
    those, handed to the workers as they are."""
    stamp = SensorStamp(workspace)
    if scenes is not None:
        refs = [SceneRef.of(scene, "", stamp=stamp) for scene in scenes]
        return CachePlan(refs, held_batcher(scenes), {})
    spec = load_split(config.split, workspace)
    load_failures: dict[str, str] = {}
    refs = index_split(workspace, spec, failures=load_failures, stamp=stamp,
                       run_kwargs=config.run_kwargs(f"cache {config.split}", progress))
    require_maps(workspace, {ref.map_name for ref in refs})  # before any write
    return CachePlan(refs, row_batcher(dict(enumerate(refs)), spec), load_failures)


def run_cache(
    config: CacheConfig,
    workspace: Workspace,
    *,
    scenes: list[Scene] | None = None,
    on_flush: Callable[[int], None] | None = None,
    progress: bool = True,
    force: bool = False,
) -> CacheResult:
    """Build (or resume, or skip) the cache of `config.split`. `on_flush(n)` runs after each
    durable flush with the number of samples written so far by this run (tests use it).
    Skipped only when complete, unchanged and without failures; `force` rebuilds everything."""
    plan = plan_cache(config, workspace, scenes, progress)
    folder = workspace.cache_dir(config.split)
    if not plan.refs:
        raise StageFailed(f"cache {config.split}: no readable scenes; "
                          + "; ".join(f"{k}: {v}" for k, v in list(plan.load_failures.items())[:3]))
    work = expected_manifest(config, workspace, plan.refs)  # what resuming must match
    stamps = [ref.stamp for ref in plan.refs]
    expected = expected_manifest(config, workspace, plan.refs)
    expected.inputs["sensors"] = stable_hash(stamps)
    existing = read_manifest(folder)
    if (not force and not plan.load_failures and existing is not None and not existing.failures
            and existing.fingerprint == expected.fingerprint):
        return CacheResult(expected, skipped=True)
    with store_lock(folder, f"cache {config.split}"):
        return _build(config, workspace, folder, plan, work.fingerprint, expected, on_flush,
                      progress, force)


def _build(config: CacheConfig, workspace: Workspace, folder: Path, plan: CachePlan,
           work_fingerprint: str, expected: Manifest, on_flush: Callable[[int], None] | None,
           progress: bool, force: bool) -> CacheResult:
    store = CacheStore(folder)
    if force:
        (folder / PROGRESS).unlink(missing_ok=True)  # resume_or_reset then starts afresh
    resume_or_reset(folder, work_fingerprint, OWNED,
                    lambda: store.create_for(
                        plan.refs, config.shard_size,
                        camera_codec(config.camera_codec, config.camera_level)))
    invalidate_changed(store, folder, [ref.stamp for ref in plan.refs])
    from flowdrive_pipeline.metric_cache.cache import MetricCacheStore

    metric_store = MetricCacheStore(workspace.metric_cache_dir(config.split))

    def write_metric(metrics: list[Any]) -> None:
        metrics = [m for m in metrics if m is not None]
        if metrics:
            metric_store.write_shard(metrics)

    run_kwargs = config.run_kwargs(f"cache {config.split}", progress)
    reuse = None
    if config.metric_cache:  # a curated split: curate's metric cache of its source has them
        from flowdrive_pipeline.metric_cache.split import reusable_metric_cache

        reuse = reusable_metric_cache(workspace, config.split, config.reference, run_kwargs)
    row_failures, written = fill_rows(
        store,
        SampleBuilder(workspace, metric_cache=config.metric_cache, reference=config.reference,
                      reuse_metric_from=reuse),
        plan.batches, parts=sample_parts, flush_every=config.flush_every,
        run_kwargs=run_kwargs, before_valid=write_metric, on_flush=on_flush)
    failures = {plan.refs[row].token: reason for row, reason in sorted(row_failures.items())}
    failures.update(plan.load_failures)
    return _finish(config, folder, expected, work_fingerprint, store.valid(), failures, written,
                   unread=len(plan.load_failures))


def _finish(config: CacheConfig, folder: Path, expected: Manifest, work_fingerprint: str,
            valid: np.ndarray, failures: dict[str, str], computed: int,
            unread: int = 0) -> CacheResult:
    """Write progress and the manifest; `unread` failures are scenes of unreadable logs, which
    have no row but count among the split's scenes."""
    atomic.write_json(folder / PROGRESS, {"fingerprint": work_fingerprint, "failures": failures})
    total = len(valid) + unread
    config.check_failures("cache", failures, total)
    expected.counts = {"scenes": total, "valid": int(valid.sum()), "failed": len(failures)}
    expected.failures = failures
    expected.extra = {
        "lidar_bev": "uint8 counts of points with z > 0.2 m per 0.25 m cell, clipped at 5; "
                     "divide by 5 for TransFuser's [0, 1] feature",
        "camera": "uint8 RGB, L0|F0|R0 crops resized to 1024x256; chunks coded "
                  f"{config.camera_codec} (level {config.camera_level})",
        "bev_semantic": "row i: x in [i, i+1)*0.25 m; column j: y in [j-128, j-127)*0.25 m",
        "runtime": {k: v for k, v in as_params(config).items() if k in RUNTIME_PARAMS},
    }
    expected.write(folder)
    return CacheResult(expected, skipped=False, computed=computed, failures=failures)
