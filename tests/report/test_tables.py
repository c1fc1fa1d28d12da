from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from flowdrive_pipeline.report.stage import write_report
from flowdrive_pipeline.report.tables import METRICS, TableRow, TableSpec, run_scores
from flowdrive_pipeline.workspace import Workspace


def write_eval(path: Path, epdms: list[float], valid: list[bool], ec: list[float]) -> None:
    n = len(epdms)
    columns = {"token": [f"t{i}" for i in range(n)], "valid": valid, "reason": [""] * n}
    for metric in METRICS:
        columns[metric] = np.ones(n)
    columns["epdms"] = np.array(epdms)
    columns["ec"] = np.array(ec)
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.table(columns), path)


def test_means_skip_invalid_rows_and_nan_ec(tmp_path: Path) -> None:
    path = tmp_path / "eval.parquet"
    write_eval(path, [0.8, 0.6, 0.0], [True, True, False], [np.nan, 0.0, 1.0])
    scores = run_scores(path)
    assert np.isclose(scores.means["epdms"], 0.7)  # the invalid row is not averaged
    assert scores.means["ec"] == 0.0  # NaN (no previous frame) skipped, invalid row excluded
    assert (scores.valid, scores.total) == (2, 3)


def test_report_writes_every_format(tmp_path: Path) -> None:
    workspace = Workspace.at(tmp_path)
    write_eval(
        workspace.run_dir("a") / "eval" / "navtest.parquet", [0.9, 0.7], [True, True], [1, 1]
    )
    spec = TableSpec(
        "main", "Main", "navtest", (TableRow("a", "Agent A"), TableRow("missing", "Not run"))
    )
    (markdown,) = write_report(workspace, "demo", None, {"main": spec})
    assert "| Agent A | 100.0 |" in markdown and "80.0 | 2/2 |" in markdown
    assert "| Not run | - |" in markdown
    out = workspace.report_dir("demo")
    assert {p.name for p in out.iterdir()} >= {"main.md", "main.tex", "main.csv", "main.png"}
    assert (out / "main.png").stat().st_size > 1000
