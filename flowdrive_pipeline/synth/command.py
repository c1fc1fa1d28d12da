"""`flowdrive synth` and `flowdrive show`: write the synthetic NAVSIM world, preview a scene.

flowdrive synth --logs 8 --seed 0                 # maps, logs, 3 cameras + LiDAR, splits
flowdrive synth --logs 200 --no-cameras --no-lidar   # metric-only world (fast)
flowdrive show <token> --split navtest --out scene.png
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from flowdrive_pipeline.cli_common import WorkspaceOption
from flowdrive_pipeline.config import load_stage_config
from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.synth.config import SynthConfig
from flowdrive_pipeline.workspace import Workspace


def synth(
    workspace: WorkspaceOption = Path("data"),
    logs: Annotated[int | None, typer.Option(help="Number of logs.")] = None,
    seed: Annotated[int | None, typer.Option(help="World seed (same seed, same world).")] = None,
    frames_per_log: Annotated[int | None, typer.Option(help="2 Hz frames per log (>= 14).")] = None,
    test_fraction: Annotated[
        float | None, typer.Option(help="Share of logs in the test split.")
    ] = None,
    width: Annotated[int | None, typer.Option(help="Camera image width (px).")] = None,
    height: Annotated[int | None, typer.Option(help="Camera image height (px).")] = None,
    cameras: Annotated[str | None, typer.Option(help="Comma-separated cameras to render.")] = None,
    no_cameras: Annotated[
        bool, typer.Option("--no-cameras", help="Render no camera images.")
    ] = False,
    no_lidar: Annotated[
        bool, typer.Option("--no-lidar", help="Write no LiDAR point clouds.")
    ] = False,
    preview: Annotated[int | None, typer.Option(help="Write this many scene previews.")] = None,
    workers: Annotated[int | None, typer.Option(help="Worker processes (0: all cores).")] = None,
) -> None:
    """Write a procedural world in the NAVSIM / OpenScene layout under <workspace>/raw."""
    from flowdrive_pipeline.synth.generate import generate_world
    from flowdrive_pipeline.synth.previews import write_previews

    overrides = {
        "logs": logs,
        "seed": seed,
        "frames_per_log": frames_per_log,
        "test_fraction": test_fraction,
        "width": width,
        "height": height,
        "cameras": "" if no_cameras else cameras,
        "lidar": False if no_lidar else None,
        "preview": preview,
        "workers": workers,
    }
    config = load_stage_config(SynthConfig, "synth", overrides)
    ws = Workspace.at(workspace)
    manifest = generate_world(ws, config)
    counts = manifest.counts
    typer.echo(
        f"synth: {counts.get('logs', 0)} logs, {counts.get('navtrain', 0)} navtrain + "
        f"{counts.get('navtest', 0)} navtest scenes in {ws.raw}"
    )
    if config.preview:
        for path in write_previews(ws, config.preview):
            typer.echo(f"preview: {path}")


def show(
    token: Annotated[str, typer.Argument(help="Scene token (the current frame's token).")],
    workspace: WorkspaceOption = Path("data"),
    split: Annotated[str | None, typer.Option(
        help="Split manifest holding the scene (default: search every split).")] = None,
    out: Annotated[Path | None, typer.Option(help="PNG to write (default: <token>.png).")] = None,
) -> None:
    """Write a preview (BEV map, agents, route, camera images) of one scene."""
    from flowdrive_pipeline.synth.previews import preview_scene

    ws = Workspace.at(workspace)
    path = out or Path(f"{token}.png")
    preview_scene(ws, split, token, path)
    typer.echo(f"wrote {path}")


__all__ = ["synth", "show", "DataError"]
