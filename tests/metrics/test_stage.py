"""The evaluate stage end to end on a tiny cached log, invalid rows and the vocabulary scorer."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from flowdrive_pipeline.cli import _register, app
from flowdrive_pipeline.metric_cache.cache import MetricCacheStore
from flowdrive_pipeline.metrics.epdms import epdms
from flowdrive_pipeline.metrics.stage import COLUMNS
from flowdrive_pipeline.pdm.submetrics import METRICS
from flowdrive_pipeline.predictions import SCHEMA, read_selected_lenient, write_predictions
from flowdrive_pipeline.workspace import Workspace
from tests.worlds.straight_road import SceneSpec, Track, constant_velocity_poses


@pytest.fixture
def cached(build, workspace: Workspace) -> Workspace:
    """One log of 4 adjacent frames (0.5 s apart) on the straight road."""
    caches = []
    for i in range(4):
        spec = SceneSpec(
            x=-40.0 + 5.0 * i,
            token=f"t{i}",
            previous_token=f"t{i - 1}" if i else None,
            tracks=[Track("car", "vehicle", 30.0, 3.5, speed=8.0)],
            t0_us=10**9 + i * 500_000,
        )
        caches.append(build(spec))
    MetricCacheStore(workspace.metric_cache_dir("tiny")).write_shard(caches)
    return workspace


def _invoke(*args: str) -> str:
    _register()
    result = CliRunner().invoke(app, list(args))
    assert result.exit_code == 0, result.output
    return result.output


def test_human_agent_end_to_end(cached: Workspace) -> None:
    out = _invoke(
        "evaluate",
        "--agent",
        "human",
        "--split",
        "tiny",
        "-w",
        str(cached.root),
        "--backend",
        "serial",
    )
    eval_dir = cached.run_dir("human") / "eval"
    table = pq.read_table(eval_dir / "tiny.parquet")
    assert table.column_names == list(COLUMNS) and table.num_rows == 4
    rows = table.to_pylist()
    assert all(r["valid"] for r in rows) and all(r["nc"] == 1.0 and r["dac"] == 1.0 for r in rows)
    assert np.isnan(rows[0]["ec"]) and all(r["ec"] == 1.0 for r in rows[1:])
    metrics = {k: np.array([rows[1][k]]) for k in METRICS}
    assert rows[1]["epdms"] == pytest.approx(float(epdms(metrics)[0]))
    header = (eval_dir / "tiny.csv").read_text().splitlines()[0].split(",")
    assert header[:3] == ["token", "valid", "no_at_fault_collisions"] and header[-1] == "score"
    summary = json.loads((eval_dir / "tiny_summary.json").read_text())
    assert summary["num_valid"] == 4 and summary["epdms"] > 0.9 and "EPDMS" in out
    again = _invoke("evaluate", "--agent", "human", "--split", "tiny", "-w", str(cached.root))
    assert "up to date" in again and (eval_dir / "manifest.json").exists()


def test_invalid_rows_are_reported_not_fatal(cached: Workspace, tmp_path: Path) -> None:
    good = constant_velocity_poses(10.0)
    nan = good.copy()
    nan[3, 1] = np.nan
    path = tmp_path / "run" / "predictions" / "tiny.parquet"
    write_predictions(path, ["t0", "t1", "ghost"], np.stack([good, nan, good])[:, None])
    out = _invoke(
        "evaluate",
        "--predictions",
        str(path),
        "--split",
        "tiny",
        "-w",
        str(cached.root),
        "--backend",
        "serial",
    )
    # predictions outside the workspace: results inside it, under eval/<name>-<hash>/
    (results,) = (cached.root / "eval").glob("tiny-*/tiny.parquet")
    assert not (tmp_path / "run" / "eval").exists()
    rows = {r["token"]: r for r in pq.read_table(results).to_pylist()}
    assert rows["t0"]["valid"] and not rows["t1"]["valid"] and "NaN" in rows["t1"]["reason"]
    assert not rows["ghost"]["valid"] and "unknown token" in rows["ghost"]["reason"]
    assert rows["t2"]["reason"] == "missing prediction" and np.isnan(rows["t2"]["epdms"])
    assert "(invalid rows as 0)" in out and "invalid rows: {" in out


def test_lenient_reader_flags_bad_rows(tmp_path: Path) -> None:
    table = pa.table(
        {
            "token": ["a", "b", "c", "c"],
            "mode": pa.array([0, 0, 0, 1], pa.int32()),
            "score": pa.array([1.0] * 4, pa.float32()),
            "selected": [True, True, False, False],
            "poses": pa.array(
                [[0.0] * 24, [0.0] * 20, [0.0] * 24, [0.0] * 24], pa.list_(pa.float32())
            ),
        }
    )
    pq.write_table(table, tmp_path / "p.parquet")
    good, bad = read_selected_lenient(tmp_path / "p.parquet")
    assert set(good) == {"a"} and "20 floats" in bad["b"] and bad["c"] == "no selected mode"
    assert SCHEMA.names[0] == "token"


def test_score_vocab_one_row_per_proposal(cached: Workspace, tmp_path: Path) -> None:
    vocab = np.stack([constant_velocity_poses(v)[:, :2] for v in (0.0, 5.0, 10.0)])  # (3, 8, 2)
    np.save(tmp_path / "vocab.npy", vocab)
    _invoke(
        "score-vocab",
        "--split",
        "tiny",
        "-w",
        str(cached.root),
        "--anchors",
        str(tmp_path / "vocab.npy"),
        "--out",
        str(tmp_path / "vocab.parquet"),
        "--backend",
        "serial",
    )
    table = pq.read_table(tmp_path / "vocab.parquet")
    cols = {name: table.column(name).to_numpy(zero_copy_only=False) for name in table.column_names}
    assert table.num_rows == 12 and set(cols["proposal"]) == {0, 1, 2}
    rows = np.flatnonzero(cols["token"] == "t0")
    ep = cols["ep"][rows[np.argsort(cols["proposal"][rows])]]
    assert ep[0] < ep[1] < ep[2]
    assert np.isnan(cols["ec"]).all()


def _evaluate_file(path: Path, root: Path, *extra: str) -> None:
    _invoke("evaluate", "--predictions", str(path), "--split", "tiny", "-w", str(root),
            "--backend", "serial", *extra)  # fmt: skip


def test_a_copied_workspace_rescores_its_own_predictions_but_not_another_file(
    cached: Workspace, tmp_path: Path
) -> None:
    """Results name their predictions relative to the results folder: in a copy of the
    workspace, new predictions of the same run replace the copied results; a file elsewhere with
    the same name is still refused, unless it holds the very predictions scored."""
    import shutil

    tokens, poses = ["t0", "t1", "t2", "t3"], constant_velocity_poses(10.0)

    def plans(scale: float) -> np.ndarray:
        return np.stack([poses * scale] * 4)[:, None]  # (4, 1, 8, 3)

    relative = Path("runs/r/predictions/tiny.parquet")
    write_predictions(cached.root / relative, tokens, plans(1.0))
    _evaluate_file(cached.root / relative, cached.root)
    copy = tmp_path / "copy"
    shutil.copytree(cached.root, copy)
    write_predictions(copy / relative, tokens, plans(0.5))
    _evaluate_file(copy / relative, copy)
    table = pq.read_table(copy / "runs/r/eval/tiny.parquet").to_pydict()
    original = pq.read_table(cached.root / "runs/r/eval/tiny.parquet").to_pydict()
    assert table["ep"] != original["ep"]  # rescored: half the speed makes less progress
    same = tmp_path / "elsewhere" / "tiny.parquet"
    same.parent.mkdir()
    shutil.copy(copy / relative, same)
    _evaluate_file(same, copy, "--out", str(copy / "runs/r/eval"))  # the same content: fine
    write_predictions(same, tokens, plans(0.8))
    with pytest.raises(AssertionError, match="give another --out"):
        _evaluate_file(same, copy, "--out", str(copy / "runs/r/eval"))
