"""The metric-only cache of a split (`evaluate --build-metric-cache`, curate): it records what
it was made from, so a changed world or PDM-Closed reference is rebuilt, never reused."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from flowdrive_pipeline.manifest import read_manifest
from flowdrive_pipeline.metric_cache.cache import MetricCacheStore
from flowdrive_pipeline.metric_cache.split import build_split_metric_cache, needs_building
from flowdrive_pipeline.synth.stage import SynthConfig, run_synth
from flowdrive_pipeline.workspace import Workspace


def _world(root: Path, logs: int = 1) -> Workspace:
    workspace = Workspace.at(root / "data")
    run_synth(SynthConfig(logs=logs, seed=4, frames_per_log=16, test_fraction=0.0, cameras="",
                          lidar=False, workers=1), workspace)  # fmt: skip
    return workspace


def test_a_metric_only_cache_is_rebuilt_when_its_world_or_reference_changes(
    tmp_path: Path,
) -> None:
    ws = _world(tmp_path)
    assert needs_building(ws, "navtrain")  # nothing there yet
    count = build_split_metric_cache(ws, "navtrain", backend="serial")
    folder = ws.metric_cache_dir("navtrain")
    assert count == len(MetricCacheStore(folder).tokens()) > 0
    assert read_manifest(folder).counts == {"scenes": count}
    assert not needs_building(ws, "navtrain")
    assert needs_building(ws, "navtrain", reference="ours")
    # the world is rewritten (same names, new log pickle): the old cache must not be reused
    log = next(ws.logs_dir("trainval").glob("*.pkl"))
    os.utime(log, ns=(log.stat().st_atime_ns, log.stat().st_mtime_ns + 10**9))
    assert needs_building(ws, "navtrain")


def test_a_cache_the_cache_stage_made_is_left_to_that_stage(tmp_path: Path) -> None:
    ws = _world(tmp_path)
    build_split_metric_cache(ws, "navtrain", backend="serial")
    (ws.metric_cache_dir("navtrain") / "manifest.json").unlink()  # as `flowdrive cache` writes it
    assert not needs_building(ws, "navtrain")


def test_given_workers_the_freshness_check_reads_the_logs_there(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """`flowdrive cache` and `evaluate --build-metric-cache` ask whether a metric-only cache
    is current by reading its split's tokens from the logs: in the workers, not the parent."""
    from flowdrive_pipeline.navsim import scene_refs

    ws = _world(tmp_path, logs=2)  # one log would be read in place, not sent to a pool
    build_split_metric_cache(ws, "navtrain", backend="serial")

    def refuse(*args: object, **kwargs: object) -> None:
        raise AssertionError("the parent cut a log into scenes")

    monkeypatch.setattr(scene_refs, "cut_scenes", refuse)  # pool workers import their own
    pool = {"backend": "process", "workers": 2}
    assert not needs_building(ws, "navtrain", run_kwargs=pool)
    log = next(ws.logs_dir("trainval").glob("*.pkl"))
    os.utime(log, ns=(log.stat().st_atime_ns, log.stat().st_mtime_ns + 10**9))
    assert needs_building(ws, "navtrain", run_kwargs=pool)
    with pytest.raises(AssertionError, match="parent cut"):
        needs_building(ws, "navtrain")  # serial: the parent reads them itself
