"""`flowdrive fields`: FlowDrive energy-field targets, one folder per parameter set.

    flowdrive fields                                  # sigma 10, eta 1, k_lat 1, k_lon 10
    flowdrive fields --sigma 20 --eta 0.5             # a second folder beside the first
    flowdrive fields --preview <token>                # Fig. 2-style PNG of one scene
"""

from __future__ import annotations

from typing import Annotated

import typer

from flowdrive_pipeline.cli_common import (
    WorkspaceOption,
    per_scene_summary,
    runner_options,
    stage_options,
)
from flowdrive_pipeline.config import config_from_flags
from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.workspace import Workspace

option = stage_options("fields")
Backend, Workers, RayAddress, MaxFailureRate = runner_options("fields")


def fields(
    split: Annotated[str | None, option("split", "Cached split to align with.")] = None,
    sigma: Annotated[float | None, option("sigma", "Eq. 2 spread (sigma_unit).")] = None,
    eta: Annotated[float | None, option("eta", "Eq. 2 risk weight.")] = None,
    k_lat: Annotated[float | None, option("k_lat", "Eq. 3 lateral weight.", "--k-lat")] = None,
    k_lon: Annotated[float | None, option("k_lon", "Eq. 3 longitudinal weight.", "--k-lon")]
    = None,
    sigma_unit: Annotated[str | None, option("sigma_unit", "m or cells.")] = None,
    resolution: Annotated[float | None, option("resolution", "Grid metres per cell.")] = None,
    workspace: WorkspaceOption = Workspace.at().root,
    backend: Backend = None,
    workers: Workers = None,
    ray_address: RayAddress = None,
    max_failure_rate: MaxFailureRate = None,
    preview: Annotated[str | None, typer.Option(help="Write a PNG for this token.")] = None,
    force: Annotated[bool, typer.Option(
        "--force", help="Recompute every scene, even when the folder is up to date.")] = False,
) -> None:
    """Compute U_risk, U_lane and their flows for every cached scene of the split."""
    from flowdrive_pipeline.fields.stage import (
        FieldsConfig,
        cached_scenes,
        fields_param_id,
        run_fields,
    )

    ws = Workspace.at(workspace)
    config = config_from_flags(FieldsConfig, "fields", locals())
    param_id = fields_param_id(config)
    if preview is not None:
        from flowdrive_pipeline.fields.preview import preview_figure

        scene = next(iter(cached_scenes(ws, config.split, only={preview})), None)
        if scene is None:
            raise DataError(ws.cache_dir(config.split), f"token {preview} is not cached")
        out = ws.fields_dir(param_id) / "preview" / f"{preview}.png"
        preview_figure(ws, config.split, scene, config.field_params(), out)
        typer.echo(f"preview -> {out}")
        return
    result = run_fields(config, ws, force=force)
    folder = ws.fields_dir(param_id)
    if result.skipped:
        typer.echo(f"fields {param_id}: up to date ({folder})")
        return
    counts = result.manifest.counts
    typer.echo(per_scene_summary(f"fields {param_id}", counts, result.computed, folder))
