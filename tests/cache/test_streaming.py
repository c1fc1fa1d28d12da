"""The cache and fields stages read their split log by log in the workers: the parent hands
out small per-log batches and never cuts a log into scenes, and a log that does not parse fails
its own scenes while the stage goes on."""

from __future__ import annotations

import dataclasses
import pickle
import shutil
from pathlib import Path
from typing import Any

import pytest

from flowdrive_pipeline.cache import stage as cache_stage
from flowdrive_pipeline.cache.stage import CacheConfig, run_cache
from flowdrive_pipeline.cache.store import CacheStore
from flowdrive_pipeline.errors import StageFailed
from flowdrive_pipeline.fields.stage import FieldsConfig, run_fields
from flowdrive_pipeline.navsim import scene_refs, splits
from flowdrive_pipeline.navsim.scene_refs import SCENES_PER_BATCH, SceneBatch
from flowdrive_pipeline.storage import rows
from flowdrive_pipeline.workspace import Workspace

pytestmark = pytest.mark.slow
CONFIG = CacheConfig(split="navtrain", backend="serial", metric_cache=False, flush_every=4)
SCENES_PER_LOG = 20 - 13  # 20 frames, 4 history + 8 future + 1 (synth's scene cut)


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """2 logs of 20 frames -> 14 navtrain scenes, small cameras."""
    from flowdrive_pipeline.synth.stage import SynthConfig, run_synth

    root = tmp_path_factory.mktemp("world") / "data"
    run_synth(SynthConfig(logs=2, frames_per_log=20, test_fraction=0.0, width=192, height=108,
                          cameras="CAM_L0,CAM_F0,CAM_R0", workers=1), Workspace.at(root))
    return root


@pytest.fixture
def ws(world: Path, tmp_path: Path) -> Workspace:
    shutil.copytree(world, tmp_path / "data")
    return Workspace.at(tmp_path / "data")


def _no_scenes_in_parent(monkeypatch: pytest.MonkeyPatch) -> None:
    """Cutting a log into scenes, or listing the split's scenes, fails in this process (pool
    workers import their own, unpatched modules)."""
    def refuse(*args: Any, **kwargs: Any) -> None:
        raise AssertionError("the parent parsed a log into scenes")

    monkeypatch.setattr(scene_refs, "cut_scenes", refuse)
    monkeypatch.setattr(splits, "load_scenes", refuse)


def test_the_parent_never_holds_the_splits_scenes(
    ws: Workspace, monkeypatch: pytest.MonkeyPatch
) -> None:
    _no_scenes_in_parent(monkeypatch)
    handed: list[Any] = []
    real = rows.run_items

    def spy(fn: Any, items: Any, **kwargs: Any) -> Any:
        handed.extend(items)
        return real(fn, items, **kwargs)

    monkeypatch.setattr(rows, "run_items", spy)
    pool = dataclasses.replace(CONFIG, backend="process", workers=2)
    result = run_cache(pool, ws, progress=False)
    assert result.manifest.counts == {"scenes": 14, "valid": 14, "failed": 0}
    fields = run_fields(FieldsConfig(backend="process", workers=2), ws, progress=False)
    assert fields.manifest.counts == {"scenes": 14, "valid": 14, "failed": 0}
    # each work item: one log's run of refs, no scenes, a fraction of a KB per scene
    assert len(handed) == 2 * 2  # cache, then fields: one batch per log
    for batch in handed:
        assert isinstance(batch, SceneBatch) and batch.scenes is None
        assert len(batch) <= SCENES_PER_BATCH and len({r.source for r in batch.refs}) == 1
        assert len(pickle.dumps(batch)) < 1000 * len(batch)


def test_a_log_that_does_not_parse_fails_its_scenes_and_the_stage_goes_on(
    ws: Workspace,
) -> None:
    broken = sorted(ws.logs_dir("trainval").glob("*.pkl"))[0]
    broken.write_bytes(broken.read_bytes()[:300])
    with pytest.raises(StageFailed, match=broken.stem):
        run_cache(CONFIG, ws, progress=False)
    result = run_cache(dataclasses.replace(CONFIG, max_failure_rate=0.6), ws, progress=False)
    assert result.manifest.counts["valid"] == SCENES_PER_LOG
    # synth's navtrain lists its tokens: each of the broken log's is recorded, with the reason
    failures = result.manifest.failures
    assert len(failures) == SCENES_PER_LOG and result.manifest.counts["scenes"] == 14
    assert all(reason.startswith("log unreadable: ") and str(broken) in reason
               for reason in failures.values())
    assert not set(failures) & set(CacheStore(ws.cache_dir("navtrain")).tokens())


def test_a_log_that_breaks_while_the_stage_runs_fails_each_of_its_scenes(
    ws: Workspace, monkeypatch: pytest.MonkeyPatch
) -> None:
    first = sorted(ws.logs_dir("trainval").glob("*.pkl"))[0]
    real = cache_stage.plan_cache

    def plan_then_break(*args: Any) -> cache_stage.CachePlan:
        plan = real(*args)  # the split is indexed; its first log then becomes unreadable
        first.write_bytes(first.read_bytes()[:300])
        scene_refs._cut_log.cache_clear()
        return plan

    monkeypatch.setattr(cache_stage, "plan_cache", plan_then_break)
    config = dataclasses.replace(CONFIG, max_failure_rate=0.6)
    result = run_cache(config, ws, progress=False)
    tokens = CacheStore(ws.cache_dir("navtrain")).tokens()
    failed = [t for t in tokens if t in result.manifest.failures]
    assert len(failed) == SCENES_PER_LOG and result.manifest.counts["valid"] == SCENES_PER_LOG
    assert all(first.name in result.manifest.failures[t] for t in failed)
