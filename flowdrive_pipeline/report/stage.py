"""The report stage: write every declared table as .md, .tex, .csv and a .png figure.

flowdrive report                      # all tables of manifests/experiments/tables.toml
flowdrive report --table main --name paper
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from flowdrive_pipeline import atomic
from flowdrive_pipeline.errors import ConfigError
from flowdrive_pipeline.report.figures import plot_table
from flowdrive_pipeline.report.tables import (
    TableSpec,
    collect,
    load_table_specs,
    to_csv,
    to_latex,
    to_markdown,
)
from flowdrive_pipeline.report.two_stage import TWO_STAGE_SPLIT, write_two_stage_table
from flowdrive_pipeline.workspace import Workspace


def write_table(spec: TableSpec, workspace: Workspace, out_dir: Path) -> str:
    """Write one table in every format; returns its markdown."""
    rows = collect(spec, workspace)
    markdown = to_markdown(spec, rows)
    atomic.write_text(out_dir / f"{spec.name}.md", markdown)
    atomic.write_text(out_dir / f"{spec.name}.tex", to_latex(spec, rows))
    atomic.write_text(out_dir / f"{spec.name}.csv", to_csv(spec, rows))
    plot_table(out_dir / f"{spec.name}.png", spec, rows)
    return markdown


def write_report(
    workspace: Workspace, name: str, tables: list[str] | None, specs: dict[str, TableSpec]
) -> list[str]:
    """Write the chosen tables (all when None) under data/reports/<name>/; returns markdowns."""
    chosen = tables or list(specs)
    unknown = [t for t in chosen if t not in specs]
    if unknown:
        raise ConfigError(f"unknown tables {unknown}; defined: {sorted(specs)}")
    out_dir = workspace.report_dir(name)
    return [write_table(specs[t], workspace, out_dir) for t in chosen]


def run_report(
    workspace: Workspace, name: str, tables: list[str] | None, split: str | None
) -> list[str]:
    """The tables of manifests/experiments/tables.toml (every table's split overridden by
    `split` when given) under data/reports/<name>/; returns their markdowns."""
    specs = load_table_specs()
    if split:
        specs = {k: replace(v, split=split) for k, v in specs.items()}
    markdowns = write_report(workspace, name, tables, specs)
    if "main" in specs:  # the methods of Table 1, two-stage (navhard) beside one-stage
        main = specs["main"]
        runs = [(row.run, row.label) for row in main.rows]
        extra = write_two_stage_table(
            workspace, workspace.report_dir(name), runs, main.split, TWO_STAGE_SPLIT
        )
        markdowns += [extra] if extra else []
    return markdowns
