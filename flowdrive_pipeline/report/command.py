"""CLI of the report stage: `flowdrive report` and `flowdrive compare`."""

from __future__ import annotations

from typing import Annotated

import typer

from flowdrive_pipeline.cli_common import WorkspaceOption
from flowdrive_pipeline.errors import ConfigError
from flowdrive_pipeline.workspace import Workspace


def _seeds(text: str | None) -> list[int] | None:
    if not text:
        return None
    try:
        return [int(s) for s in text.replace(" ", ",").split(",") if s]
    except ValueError as exc:
        raise ConfigError(f"--seeds takes integers separated by commas, got {text!r}") from exc


SeedsOption = Annotated[
    str | None,
    typer.Option("--seeds", help="Seeds of learned runs, e.g. 0,1,2 (runs <run>-s<seed>)."),
]


def report(
    workspace: WorkspaceOption = Workspace.at().root,
    name: Annotated[str, typer.Option(help="Report folder under data/reports/.")] = "main",
    table: Annotated[
        list[str] | None, typer.Option(help="Table(s) from manifests/experiments/tables.toml.")
    ] = None,
    split: Annotated[str | None, typer.Option(help="Override every table's split.")] = None,
    seeds: SeedsOption = None,
    sweep: Annotated[
        str | None, typer.Option(help="Sweep (data/sweeps/<name>/) of the sweep table.")
    ] = None,
) -> None:
    """Paper-style EPDMS tables with 95 % CIs (.md, .tex, .csv) and figures (.png)."""
    from flowdrive_pipeline.report.stage import run_report

    run_report(Workspace.at(workspace), name, table, split, _seeds(seeds), sweep)


def compare(
    run_a: Annotated[str, typer.Argument(help="Run(s) A: NAME, NAME1,NAME2 or a glob.")],
    run_b: Annotated[str, typer.Argument(help="Run(s) B, the same forms.")],
    split: Annotated[str, typer.Option(help="Evaluated split.")] = "navtest",
    seeds: SeedsOption = None,
    workspace: WorkspaceOption = Workspace.at().root,
) -> None:
    """Paired per-scene difference A - B of EPDMS and each sub-metric, bootstrap 95 % CI."""
    from flowdrive_pipeline.report.compare import main as compare_main

    typer.echo(compare_main(Workspace.at(workspace), run_a, run_b, split, _seeds(seeds)))
