"""The two-stage column of `flowdrive report`: per-method means with bootstrap CIs."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from flowdrive_pipeline.report.stats import METRICS
from flowdrive_pipeline.report.two_stage import (
    bootstrap_mean,
    to_markdown,
    two_stage_rows,
    write_two_stage_table,
)
from flowdrive_pipeline.workspace import Workspace


def _write_run(ws: Workspace, run: str, scenes: list[float], groups: list[float]) -> None:
    folder = ws.run(run).eval_dir
    folder.mkdir(parents=True)
    n = len(scenes) + 1  # the last row invalid: it counts for neither column
    table = {"token": [f"t{i}" for i in range(n)], "valid": [True] * len(scenes) + [False]}
    table |= {m: [1.0] * n for m in METRICS if m != "epdms"} | {"epdms": scenes + [0.0]}
    pq.write_table(pa.table(table), folder / "navtest.parquet")
    g = np.asarray(groups)
    pq.write_table(pa.table({"epdms": g, "epdms_stage_one": np.minimum(g + 0.1, 1.0),
                             "epdms_stage_two": g}), folder / "navhard_groups.parquet")  # fmt: skip


def test_bootstrap_interval_brackets_the_mean_and_skips_nan() -> None:
    rng = np.random.default_rng(1)
    values = np.concatenate([rng.uniform(0.5, 1.0, 200), [np.nan]])
    interval = bootstrap_mean(values)
    assert interval.count == 200
    assert interval.low < interval.mean < interval.high
    assert interval.high - interval.low < 0.05  # ~ 4 sigma / sqrt(200) of a U(0.5, 1)
    assert bootstrap_mean(np.array([0.7, 0.7])).low == 0.7


def test_table_puts_two_stage_beside_one_stage_for_every_evaluated_method(tmp_path) -> None:
    ws = Workspace.at(tmp_path)
    _write_run(ws, "human", [0.9, 0.95, 1.0], [0.85, 0.9, np.nan])
    _write_run(ws, "constant-velocity", [0.7, 0.8, 0.75], [0.5, 0.6, 0.55])
    runs = [("human", "Human agent"), ("constant-velocity", "Constant velocity"), ("tiny", "X")]
    rows = two_stage_rows(ws, runs, "navtest", "navhard")
    assert [r.label for r in rows] == ["Human agent", "Constant velocity"]  # tiny: not evaluated
    assert rows[0].one_stage.mean == np.mean([0.9, 0.95, 1.0])  # invalid row left out
    assert rows[0].two_stage["combined"].mean == np.mean([0.85, 0.9])  # NaN group left out
    markdown = to_markdown(rows, "navtest", "navhard")
    assert "| Human agent | 95.0 [" in markdown and "| 2 |" in markdown
    assert write_two_stage_table(ws, tmp_path / "report", "main", runs, "navtest", "navhard")
    assert (tmp_path / "report" / "main_two_stage.csv").read_text().count("\n") == 3
