"""The two-stage EPDMS (navhard protocol) beside the one-stage one, per method, with 95 % CIs.

    rows = two_stage_rows(workspace, [("human", "Human agent"), ...], "navtest", "navhard")
    markdown = to_markdown(rows, "navtest", "navhard")

One-stage: the mean EPDMS over valid tokens of `eval/<one_split>.parquet` (navsim
`average_all_frames`), CI a bootstrap over scenes. Two-stage: navsim's combined score, the mean
over groups of (g_now + g_prev) / 2 (`eval/<two_split>_groups.parquet`, written by
metrics/two_stage_evaluate.py), CI a bootstrap over groups, since a group is the unit
navsim averages; the stage-one and stage-two summaries come with it. Intervals are
report/stats.py's `mean_ci` (`scipy.stats.bootstrap`, 95 %; DESIGN.md "Statistics").
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from flowdrive_pipeline import atomic
from flowdrive_pipeline.report.sources import check_scored_on_this_world, load_scores
from flowdrive_pipeline.report.stats import mean_ci
from flowdrive_pipeline.workspace import Workspace


@dataclass(frozen=True)
class Interval:
    mean: float
    low: float
    high: float
    count: int

    def cell(self) -> str:
        """x100 like the paper's tables: `81.2 [78.0, 84.1]`."""
        if np.isnan(self.mean):
            return "-"
        return f"{100 * self.mean:.1f} [{100 * self.low:.1f}, {100 * self.high:.1f}]"


def bootstrap_mean(values: np.ndarray) -> Interval:
    """Mean and bootstrap 95 % CI of the finite values (NaN skipped): report/stats.py's
    `mean_ci`, so every table of the report computes its intervals the same way."""
    estimate = mean_ci(np.asarray(values, np.float64))
    return Interval(estimate.mean, estimate.low, estimate.high, estimate.n)


def one_stage_epdms(workspace: Workspace, run: str, split: str) -> Interval | None:
    """The run's one-stage EPDMS over its valid scenes (as the one-stage tables read it)."""
    scores = load_scores("eval", workspace, run, split)
    if scores is None:
        return None
    return bootstrap_mean(scores.values["epdms"][scores.valid])


def two_stage_epdms(workspace: Workspace, run: str, split: str) -> dict[str, Interval] | None:
    """{"combined", "stage_one", "stage_two"} of a run's two-stage evaluation, or None."""
    path = workspace.run(run).eval_dir / f"{split}_groups.parquet"
    if not path.exists():
        return None
    check_scored_on_this_world(workspace, run, split, path)
    table = pq.read_table(path).to_pydict()
    return {
        "combined": bootstrap_mean(np.asarray(table["epdms"], np.float64)),
        "stage_one": bootstrap_mean(np.asarray(table["epdms_stage_one"], np.float64)),
        "stage_two": bootstrap_mean(np.asarray(table["epdms_stage_two"], np.float64)),
    }


@dataclass(frozen=True)
class MethodRow:
    label: str
    one_stage: Interval | None
    two_stage: dict[str, Interval] | None


def two_stage_rows(
    workspace: Workspace, runs: list[tuple[str, str]], one_split: str, two_split: str
) -> list[MethodRow]:
    """One row per (run, label); runs evaluated on neither split are left out."""
    rows = []
    for run, label in runs:
        one, two = (
            one_stage_epdms(workspace, run, one_split),
            two_stage_epdms(workspace, run, two_split),
        )
        if one is not None or two is not None:
            rows.append(MethodRow(label, one, two))
    return rows


def to_markdown(rows: list[MethodRow], one_split: str, two_split: str) -> str:
    header = (
        f"| Method | EPDMS one-stage ({one_split}) | EPDMS two-stage ({two_split}) | "
        "stage one | stage two | groups |\n|---|---|---|---|---|---|\n"
    )
    lines = []
    for r in rows:
        two = r.two_stage or {}
        cells = [
            r.one_stage.cell() if r.one_stage else "-",
            *(two[k].cell() if k in two else "-" for k in ("combined", "stage_one", "stage_two")),
            str(two["combined"].count) if two else "-",
        ]
        lines.append(f"| {r.label} | " + " | ".join(cells) + " |")
    note = (
        "\nEPDMS x100, mean [95 % bootstrap CI]; one-stage over scenes, two-stage over groups "
        "(navsim's combined score: stage 1 x weighted stage 2, reactive traffic).\n"
    )
    return header + "\n".join(lines) + "\n" + note


def write_two_stage_table(
    workspace: Workspace,
    out_dir: Path,
    table: str,
    runs: list[tuple[str, str]],
    one_split: str,
    two_split: str,
) -> str | None:
    """`<table>_two_stage.md` / `.csv` under the report folder when any run has a two-stage
    evaluation."""
    rows = two_stage_rows(workspace, runs, one_split, two_split)
    if not any(r.two_stage for r in rows):
        return None
    markdown = to_markdown(rows, one_split, two_split)
    atomic.write_text(out_dir / f"{table}_two_stage.md", markdown)
    csv = [
        "method,one_stage,one_low,one_high,two_stage,two_low,two_high,stage_one,stage_two,groups"
    ]
    for r in rows:
        one = r.one_stage or Interval(np.nan, np.nan, np.nan, 0)
        two = r.two_stage or {k: Interval(np.nan, np.nan, np.nan, 0)
                              for k in ("combined", "stage_one", "stage_two")}  # fmt: skip
        c = two["combined"]
        values = [one.mean, one.low, one.high, c.mean, c.low, c.high,
                  two["stage_one"].mean, two["stage_two"].mean]  # fmt: skip
        csv.append(",".join([r.label, *(f"{v:.6f}" for v in values), str(c.count)]))
    atomic.write_text(out_dir / f"{table}_two_stage.csv", "\n".join(csv) + "\n")
    return markdown
