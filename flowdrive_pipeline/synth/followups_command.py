"""`flowdrive synth-followups`: the two-stage (navhard-like) split of a synthetic world.

flowdrive synth --logs 8 && flowdrive synth-followups --groups-per-log 2
flowdrive cache --split navhard && flowdrive evaluate --agent human --split navhard
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from flowdrive_pipeline.cli_common import WorkersOption, WorkspaceOption
from flowdrive_pipeline.config import load_stage_config
from flowdrive_pipeline.synth.followups import FollowupConfig, generate_followups
from flowdrive_pipeline.workspace import Workspace


def synth_followups(
    workspace: WorkspaceOption = Path("data"),
    split: Annotated[str | None, typer.Option(help="Name of the two-stage split written.")] = None,
    source_split: Annotated[
        str | None, typer.Option(help="Split whose scenes become stage 1.")
    ] = None,
    groups_per_log: Annotated[
        int | None, typer.Option(help="Stage-1 now/prev groups per log.")
    ] = None,
    lateral_offsets: Annotated[
        str | None, typer.Option(help="Comma-separated lateral offsets (m, left +).")
    ] = None,
    speed_factors: Annotated[
        str | None, typer.Option(help="Comma-separated speed factors.")
    ] = None,
    workers: WorkersOption = None,
) -> None:
    """Render stage-2 follow-up scenes from the world and write the two-stage split."""
    overrides = {
        "split": split,
        "source_split": source_split,
        "groups_per_log": groups_per_log,
        "lateral_offsets": lateral_offsets,
        "speed_factors": speed_factors,
        "workers": workers,
    }
    config = load_stage_config(FollowupConfig, "synth-followups", overrides)
    ws = Workspace.at(workspace)
    manifest = generate_followups(ws, config)
    counts = manifest.counts
    typer.echo(
        f"synth-followups: {counts.get('groups', 0)} groups, {counts.get('stage_one', 0)} stage-1"
        f" + {counts.get('stage_two', 0)} stage-2 scenes -> split {config.split} "
        f"({manifest.extra.get('seconds_per_stage_two_scene', 0.0):.2f} s per stage-2 scene)"
    )
