"""Paper-style EPDMS tables (FlowDrive Tables 1-3) from runs' evaluation parquets.

A table is declared in `manifests/experiments/tables.toml`: a title, a split, and rows that each
name a run (`data/runs/<run>/eval/<split>.parquet`) and a label, optionally with extra columns
(e.g. the ablation switches or the sweep's sigma/eta). Values are means over valid tokens, as
navsim's `average_all_frames` row (NaN skipped; EC is NaN for frames without a predecessor),
shown x100 like the paper.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from flowdrive_pipeline.errors import ConfigError, DataError
from flowdrive_pipeline.metrics.submetrics import HEADERS, SCORED
from flowdrive_pipeline.workspace import EXPERIMENTS_DIR, Workspace

# the columns of every table: the sub-metrics and EPDMS, with their headers (one registry)
METRICS: tuple[str, ...] = SCORED


@dataclass(frozen=True)
class TableRow:
    run: str
    label: str
    extra: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class TableSpec:
    name: str
    title: str
    split: str
    rows: tuple[TableRow, ...]
    extra_columns: tuple[str, ...] = ()


@dataclass(frozen=True)
class RunScores:
    """Mean sub-metrics of one run on one split, plus how many tokens were valid."""

    means: dict[str, float]
    valid: int
    total: int


def load_table_specs(path: Path = EXPERIMENTS_DIR / "tables.toml") -> dict[str, TableSpec]:
    try:
        with open(path, "rb") as f:
            raw = tomllib.load(f)
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read table definitions ({exc})") from exc
    specs = {}
    for name, table in raw.get("tables", {}).items():
        extra_columns = tuple(table.get("extra_columns", ()))
        rows = tuple(
            TableRow(
                run=row["run"],
                label=row.get("label", row["run"]),
                extra={c: str(row.get(c, "")) for c in extra_columns},
            )
            for row in table.get("rows", [])
        )
        specs[name] = TableSpec(name, table.get("title", name), table.get("split", "navtest"), rows,
                                extra_columns)  # fmt: skip
    return specs


def run_scores(eval_parquet: Path) -> RunScores:
    """Means over the valid tokens of an evaluation parquet (DESIGN.md evaluation contract)."""
    if not eval_parquet.exists():
        raise DataError(eval_parquet, "evaluation not found: run `flowdrive evaluate` first")
    table = pq.read_table(eval_parquet)
    valid = table.column("valid").to_numpy(zero_copy_only=False).astype(bool)
    means = {}
    for metric in METRICS:
        values = table.column(metric).to_numpy(zero_copy_only=False).astype(np.float64)[valid]
        finite = values[np.isfinite(values)]
        means[metric] = float(finite.mean()) if finite.size else float("nan")
    return RunScores(means, int(valid.sum()), len(valid))


def collect(spec: TableSpec, workspace: Workspace) -> list[tuple[TableRow, RunScores | None]]:
    """Scores of every row whose run has been evaluated; missing runs give None (shown as -)."""
    rows = []
    for row in spec.rows:
        path = workspace.run(row.run).eval_table(spec.split)
        rows.append((row, run_scores(path) if path.exists() else None))
    return rows


def _cells(scores: RunScores | None) -> list[str]:
    if scores is None:
        return ["-"] * len(METRICS)
    return ["-" if np.isnan(scores.means[m]) else f"{100 * scores.means[m]:.1f}" for m in METRICS]


def to_markdown(spec: TableSpec, rows: list[tuple[TableRow, RunScores | None]]) -> str:
    header = ["Method", *spec.extra_columns, *(HEADERS[m] + " ↑" for m in METRICS), "valid"]
    lines = [f"**{spec.title}** (split `{spec.split}`)", "", "| " + " | ".join(header) + " |"]
    lines.append("|" + "---|" * len(header))
    for row, scores in rows:
        count = "-" if scores is None else f"{scores.valid}/{scores.total}"
        cells = [row.label, *(row.extra[c] for c in spec.extra_columns), *_cells(scores), count]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def to_latex(spec: TableSpec, rows: list[tuple[TableRow, RunScores | None]]) -> str:
    columns = "l" + "c" * (len(spec.extra_columns) + len(METRICS))
    header = ["Method", *spec.extra_columns, *(HEADERS[m] for m in METRICS)]
    body = [
        " & ".join([row.label, *(row.extra[c] for c in spec.extra_columns), *_cells(s)]) + r" \\"
        for row, s in rows
    ]
    return "\n".join(
        [
            r"\begin{table}[t]", r"\centering", rf"\caption{{{spec.title}}}",
            rf"\begin{{tabular}}{{{columns}}}", r"\toprule", " & ".join(header) + r" \\",
            r"\midrule", *body, r"\bottomrule", r"\end{tabular}", r"\end{table}", "",
        ]
    )  # fmt: skip


def to_csv(spec: TableSpec, rows: list[tuple[TableRow, RunScores | None]]) -> str:
    header = ["method", "run", *spec.extra_columns, *METRICS, "valid", "total"]
    lines = [",".join(header)]
    for row, scores in rows:
        values = ["" if scores is None else f"{scores.means[m]:.6f}" for m in METRICS]
        counts = ["", ""] if scores is None else [str(scores.valid), str(scores.total)]
        extra = [row.extra[c] for c in spec.extra_columns]
        lines.append(",".join([row.label, row.run, *extra, *values, *counts]))
    return "\n".join(lines) + "\n"
