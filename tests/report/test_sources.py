"""A report refuses scores made on another world than today's (a metric cache since rebuilt)."""

from __future__ import annotations

from pathlib import Path

import pytest

from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.manifest import Manifest
from flowdrive_pipeline.metrics.stage import metric_cache_fingerprint
from flowdrive_pipeline.report.sources import check_scored_on_this_world, load_scores
from flowdrive_pipeline.workspace import Workspace


def _world(tmp_path: Path, seed: int) -> Workspace:
    """A navtest cache made from world `seed`, and a run scored on the cache of world 0."""
    ws = Workspace.at(tmp_path / "data")
    Manifest(stage="cache", params={"split": "navtest"}, inputs={"world": str(seed)}).write(
        ws.cache_dir("navtest")
    )
    if seed == 0:
        scored_on = metric_cache_fingerprint(ws.metric_cache_dir("navtest"))
        splits = {"navtest": {"inputs": {"metric_cache": scored_on, "predictions": "p"}}}
        Manifest(stage="evaluate", params={}, extra={"splits": splits}).write(
            ws.run("tiny-s0").eval_dir
        )
        ws.run("tiny-s0").eval_table("navtest").write_bytes(b"")  # only its record is read
    return ws


def test_scores_of_a_rebuilt_world_are_refused_with_the_file_named(tmp_path: Path) -> None:
    ws = _world(tmp_path, seed=0)
    table = ws.run("tiny-s0").eval_table("navtest")
    check_scored_on_this_world(ws, "tiny-s0", "navtest", table)  # the same world: fine
    _world(tmp_path, seed=1)  # synth + curate + cache again, evaluate not rerun
    with pytest.raises(DataError, match="rerun `flowdrive evaluate`") as err:
        load_scores("eval", ws, "tiny-s0", "navtest")
    assert str(table) in str(err.value)
    # results without such a record (an older folder) are not judged
    check_scored_on_this_world(ws, "tiny-s0", "navhard", ws.run("tiny-s0").eval_table("navhard"))


def test_two_stage_results_of_a_rebuilt_world_are_refused(tmp_path: Path) -> None:
    """Two-stage results record their metric cache in `<split>_summary.json`."""
    import json

    from flowdrive_pipeline.report.two_stage import two_stage_epdms

    ws = Workspace.at(tmp_path / "data")
    cache = ws.cache_dir("navhard")
    Manifest(stage="cache", params={"split": "navhard"}, inputs={"world": "0"}).write(cache)
    eval_dir = ws.run("tiny-s0").eval_dir
    eval_dir.mkdir(parents=True)
    used = {"inputs": {"metric_cache": metric_cache_fingerprint(ws.metric_cache_dir("navhard"))}}
    (eval_dir / "navhard_summary.json").write_text(json.dumps(used))
    (eval_dir / "navhard_groups.parquet").write_bytes(b"")
    Manifest(stage="cache", params={"split": "navhard"}, inputs={"world": "1"}).write(cache)
    with pytest.raises(DataError, match="navhard's is"):
        two_stage_epdms(ws, "tiny-s0", "navhard")
