"""`flowdrive curate`: navtrain / navtest as curated filters over a synthetic world's lists.

flowdrive curate                                   # after `flowdrive synth`, before `cache`
flowdrive curate --cv-threshold 0.8 --human-threshold 0.8
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from flowdrive_pipeline.cli_common import WorkersOption, WorkspaceOption
from flowdrive_pipeline.config import load_stage_config
from flowdrive_pipeline.workspace import Workspace


def curate(
    workspace: WorkspaceOption = Path("data"),
    cv_threshold: Annotated[float | None, typer.Option(
        help="Drop scenes constant velocity scores above this EPDMS.")] = None,
    human_threshold: Annotated[float | None, typer.Option(
        help="Drop scenes the human scores below this EPDMS.")] = None,
    backend: Annotated[str | None, typer.Option(help="process, serial or ray.")] = None,
    workers: WorkersOption = None,
) -> None:
    """Score the uncurated scenes (metric cache only, no sensors) and write the curated splits."""
    from flowdrive_pipeline.curation.measures import format_measures
    from flowdrive_pipeline.curation.stage import CurateConfig, curate_world

    config = load_stage_config(CurateConfig, "curate", {
        "cv_threshold": cv_threshold, "human_threshold": human_threshold,
        "backend": backend, "workers": workers,
    })
    for result in curate_world(Workspace.at(workspace), config):
        for line in format_measures(result.split, result.measures):
            typer.echo(line)
