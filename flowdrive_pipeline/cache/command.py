"""`flowdrive cache`: TransFuser features/targets + metric cache of a split, as sharded zarr.

    flowdrive cache --split navtrain
    flowdrive cache --split navtest --backend ray --address auto
    flowdrive cache --split navtrain --verify
    flowdrive cache --split navtrain --camera-codec jpeg --camera-level 95
"""

from __future__ import annotations

from typing import Annotated

import typer

from flowdrive_pipeline.cache.stage import CacheConfig, run_cache
from flowdrive_pipeline.cache.verify import verify_cache
from flowdrive_pipeline.cli_common import (
    RayAddressOption,
    WorkersOption,
    WorkspaceOption,
    per_scene_summary,
)
from flowdrive_pipeline.config import load_stage_config
from flowdrive_pipeline.workspace import Workspace


def cache(
    split: Annotated[str, typer.Option("--split", help="Split manifest name.")] = "navtrain",
    workspace: WorkspaceOption = Workspace.at().root,
    backend: Annotated[str | None, typer.Option(help="process, serial or ray.")] = None,
    workers: WorkersOption = None,
    address: RayAddressOption = None,
    max_failure_rate: Annotated[float | None, typer.Option(help="Fail above this rate.")] = None,
    shard_size: Annotated[int | None, typer.Option(help="Samples per shard file.")] = None,
    camera_codec: Annotated[str | None, typer.Option(
        help="webp-lossless (bit-exact), jpeg (lossy) or zstd (fastest reads).")] = None,
    camera_level: Annotated[int | None, typer.Option(
        help="webp-lossless: effort 0-6; jpeg: quality 1-100; zstd: level 1-22.")] = None,
    no_metric_cache: Annotated[bool, typer.Option("--no-metric-cache",
                                                  help="Skip the metric cache.")] = False,
    verify: Annotated[bool, typer.Option("--verify", help="Re-read every sample.")] = False,
    force: Annotated[bool, typer.Option(
        "--force", help="Rebuild the whole split, even when it is up to date.")] = False,
) -> None:
    """Cache camera, LiDAR BEV, status, trajectory, boxes, BEV semantics and the metric cache."""
    ws = Workspace.at(workspace)
    if verify:
        corrupt = verify_cache(ws, split)
        for token, problem in corrupt.items():
            typer.echo(f"corrupt {token}: {problem}")
        typer.echo(f"verify {split}: {len(corrupt)} corrupt samples"
                   + ("; rerun `flowdrive cache` to rebuild them" if corrupt else ""))
        raise typer.Exit(1 if corrupt else 0)
    config = load_stage_config(CacheConfig, "cache", {
        "split": split, "backend": backend, "workers": workers, "ray_address": address,
        "max_failure_rate": max_failure_rate, "shard_size": shard_size,
        "camera_codec": camera_codec, "camera_level": camera_level,
        "metric_cache": False if no_metric_cache else None,
    })
    result = run_cache(config, ws, force=force)
    folder = ws.cache_dir(split)
    if result.skipped:
        typer.echo(f"cache {split}: up to date ({folder})")
        return
    typer.echo(per_scene_summary(f"cache {split}", result.manifest.counts, result.computed, folder))
    for token, reason in list(result.failures.items())[:10]:
        typer.echo(f"  failed {token}: {reason}")
