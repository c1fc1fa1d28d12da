"""CLI of the report stage: `flowdrive report` (and `flowdrive sweep`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from flowdrive_pipeline.cli_common import WorkspaceOption
from flowdrive_pipeline.report.stage import run_report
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
    ws = Workspace.at(workspace)
    for markdown in run_report(ws, name, table, split):
        typer.echo(markdown)
    typer.echo(f"written to {ws.report_dir(name)}")


def sweep(
    ctx: typer.Context,
    config: Annotated[
        Path, typer.Option("--config", help="Experiment trained at every grid point.")
    ] = Path("manifests/experiments/tiny.toml"),
    train_split: Annotated[str, typer.Option(help="Split to train on.")] = "navtrain",
    test_split: Annotated[str, typer.Option(help="Split to predict and score.")] = "navtest",
    epochs: Annotated[int | None, typer.Option(help="Override the experiment's epochs.")] = None,
    workspace: WorkspaceOption = Workspace.at().root,
) -> None:
    """The flow-field parameter sweep (FlowDrive Table 3).

    Grid flags take one or more values: --sigma 10 20 40 --eta 1 0.5 --k-lat 1 --k-lon 10;
    parameters not given keep the paper's best setting. Every grid point runs fields, train,
    predict and evaluate as run `sweep-<point>`; the table goes to data/reports/sweep/.
    """
    from flowdrive_pipeline.report.grid import parse_grid
    from flowdrive_pipeline.report.sweep import SweepPlan, run_sweep

    grid = parse_grid(list(ctx.args))
    plan = SweepPlan(config, train_split, test_split, epochs)
    print(run_sweep(Workspace.at(workspace), plan, grid))
