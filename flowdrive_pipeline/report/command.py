"""CLI of the report stage: `flowdrive report` (and `flowdrive sweep`)."""

from __future__ import annotations

from typing import Annotated

import typer

from flowdrive_pipeline.cli_common import WorkspaceOption
from flowdrive_pipeline.report import report as report_stage
from flowdrive_pipeline.workspace import Workspace


def report(
    workspace: WorkspaceOption = Workspace.at().root,
    name: Annotated[str, typer.Option(help="Report folder under data/reports/.")] = "main",
    table: Annotated[
        list[str] | None, typer.Option(help="Table(s) from manifests/experiments/tables.toml.")
    ] = None,
    split: Annotated[str | None, typer.Option(help="Override every table's split.")] = None,
) -> None:
    """Paper-style EPDMS tables (.md, .tex, .csv) and figures (.png) from evaluated runs."""
    report_stage.main(Workspace.at(workspace), name, table, split)
