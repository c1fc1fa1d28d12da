"""`flowdrive curate`: navtrain / navtest as curated filters over a synthetic world's lists.

flowdrive curate                                   # after `flowdrive synth`, before `cache`
flowdrive curate --cv-threshold 0.8 --human-threshold 0.8
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from flowdrive_pipeline.cli_common import WorkspaceOption, runner_options, stage_options
from flowdrive_pipeline.config import config_from_flags
from flowdrive_pipeline.workspace import Workspace

option = stage_options("curate")
Backend, Workers, RayAddress, MaxFailureRate = runner_options("curate")


def curate(
    workspace: WorkspaceOption = Path("data"),
    cv_threshold: Annotated[float | None, option(
        "cv_threshold", "Drop scenes constant velocity scores above this EPDMS.")] = None,
    human_threshold: Annotated[float | None, option(
        "human_threshold", "Drop scenes the human scores below this EPDMS.")] = None,
    backend: Backend = None,
    workers: Workers = None,
    ray_address: RayAddress = None,
    max_failure_rate: MaxFailureRate = None,
) -> None:
    """Score the uncurated scenes (metric cache only, no sensors) and write the curated splits."""
    from flowdrive_pipeline.curation.measures import format_measures
    from flowdrive_pipeline.curation.stage import CurateConfig, run_curate

    config = config_from_flags(CurateConfig, "curate", locals())
    for result in run_curate(config, Workspace.at(workspace)):
        for line in format_measures(result.split, result.measures):
            typer.echo(line)
