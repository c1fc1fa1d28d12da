"""`flowdrive synth` and `flowdrive show`: write the synthetic NAVSIM world, preview a scene.

flowdrive synth --logs 8 --seed 0                 # maps, logs, 8 cameras + LiDAR, splits
flowdrive synth --logs 8 --layout navsim --data-root /tmp/ws/dataset   # navsim's dataset/
flowdrive synth --logs 200 --no-cameras --no-lidar   # metric-only world (fast, empty clouds)
flowdrive synth --logs 120 --seed 1 --no-cameras --no-lidar --jaywalkers-per-min 4.5  # a rate study
flowdrive show <token> --split navtest --out scene.png
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from flowdrive_pipeline.cli_common import WorkspaceOption, stage_options
from flowdrive_pipeline.config import config_from_flags
from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.manifest import Manifest
from flowdrive_pipeline.workspace import Workspace

option = stage_options("synth")

# the scenario parameters of stages/synth.toml (synth/traffic/scenarios/), so that a rate
# study, or a plan's [world] table, sets them like any other flag
CutIns = Annotated[float | None, option("cut_ins_per_min", "Cut-ins set up per minute.")]
LeadBrakes = Annotated[float | None, option("lead_brakes_per_min",
                                            "Hard-braking leaders per minute.")]
Jaywalkers = Annotated[float | None, option("jaywalkers_per_min", "Jaywalkers per minute.")]
Occluded = Annotated[float | None, option("occluded_share",
                                          "Jaywalkers that wait between parked cars.")]
Blockages = Annotated[float | None, option("blockages_per_min", "Blocked lanes per minute.")]
CarparkExits = Annotated[float | None, option("carpark_exits_per_min",
                                              "Cars leaving a parking strip per minute.")]
LeftWeight = Annotated[float | None, option("left_turn_weight",
                                            "Ego left-turn weight (straight 0.8, right 1).")]
Oncoming = Annotated[float | None, option("oncoming_share",
                                          "Ego left turns given oncoming traffic.")]
TrafficLaneChanges = Annotated[float | None, option("traffic_lane_changes_per_min",
                                                    "Lane changes per traffic vehicle-minute.")]
RedStarts = Annotated[float | None, option("red_start_share",
                                           "Logs whose ego meets its first light on red.")]


def synth(
    workspace: WorkspaceOption = Path("data"),
    logs: Annotated[int | None, option("logs", "Number of logs.")] = None,
    seed: Annotated[int | None, option("seed", "World seed (same seed, same world).")] = None,
    frames_per_log: Annotated[int | None, option("frames_per_log",
                                                 "2 Hz frames per log (>= 14).")] = None,
    test_fraction: Annotated[float | None, option("test_fraction",
                                                  "Share of logs in the test split.")] = None,
    width: Annotated[int | None, option("width", "Camera image width (px).")] = None,
    height: Annotated[int | None, option("height", "Camera image height (px).")] = None,
    cameras: Annotated[str | None, option("cameras", "Comma-separated cameras to render.")] = None,
    no_cameras: Annotated[
        bool, typer.Option("--no-cameras", help="Render no camera images (--cameras '').")
    ] = False,
    lidar: Annotated[bool | None, option("lidar", "Write LiDAR sweeps (else empty clouds).",
                                         "--lidar/--no-lidar")] = None,
    preview: Annotated[int | None, option("preview", "Write this many scene previews.")] = None,
    layout: Annotated[str | None, option(
        "layout", "Splits as TOML + navsim YAMLs (flowdrive) or navsim YAMLs only (navsim).")
    ] = None,
    workers: Annotated[int | None, option("workers", "Worker processes (0: all cores).")] = None,
    max_failure_rate: Annotated[float | None, option(
        "max_failure_rate", "Fail the stage above this share of failed logs.")] = None,
    cut_ins_per_min: CutIns = None,
    lead_brakes_per_min: LeadBrakes = None,
    jaywalkers_per_min: Jaywalkers = None,
    occluded_share: Occluded = None,
    blockages_per_min: Blockages = None,
    carpark_exits_per_min: CarparkExits = None,
    left_turn_weight: LeftWeight = None,
    oncoming_share: Oncoming = None,
    traffic_lane_changes_per_min: TrafficLaneChanges = None,
    red_start_share: RedStarts = None,
) -> None:
    """Write a procedural world in navsim's dataset layout into the data root (--data-root,
    $OPENSCENE_DATA_ROOT, else <workspace>/raw)."""
    from flowdrive_pipeline.synth.output.previews import write_previews
    from flowdrive_pipeline.synth.stage import SynthConfig, run_synth

    if no_cameras:
        cameras = ""
    config = config_from_flags(SynthConfig, "synth", locals())
    ws = Workspace.at(workspace)
    _print_world(run_synth(config, ws), ws)
    if config.preview:
        for path in write_previews(ws, config.preview):
            typer.echo(f"preview: {path}")


def _print_world(manifest: Manifest, ws: Workspace) -> None:
    counts = manifest.counts
    typer.echo(
        f"synth: {counts.get('logs', 0)} logs, {counts.get('navtrain', 0)} navtrain + "
        f"{counts.get('navtest', 0)} navtest scenes in {ws.raw} (uncurated: "
        f"`flowdrive curate` filters them)"
    )
    scenes = counts.get("navtrain", 0) + counts.get("navtest", 0)
    if scenes:
        typer.echo(f"  standstill starts (< 0.5 m/s): "
                   f"{counts.get('standstill_scenes', 0) / scenes:.1%} of all scenes")


def show(
    token: Annotated[str, typer.Argument(help="Scene token (the current frame's token).")],
    workspace: WorkspaceOption = Path("data"),
    split: Annotated[str | None, typer.Option(
        help="Split manifest holding the scene (default: search every split).")] = None,
    out: Annotated[Path | None, typer.Option(help="PNG to write (default: <token>.png).")] = None,
) -> None:
    """Write a preview (BEV map, agents, route, camera images) of one scene."""
    from flowdrive_pipeline.synth.output.previews import preview_scene

    ws = Workspace.at(workspace)
    path = out or Path(f"{token}.png")
    preview_scene(ws, split, token, path)
    typer.echo(f"wrote {path}")


__all__ = ["synth", "show", "DataError"]
