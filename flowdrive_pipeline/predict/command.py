"""`flowdrive predict`: all modes and scores of a trained run on a cached split.

flowdrive predict --run NAME --split navtest [--figures 4] [--submission]
    [--seed 0] [--tokens T1,T2,... | --tokens @tokens.txt] [--out other.parquet]
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import torch
import typer

from flowdrive_pipeline.config import load_stage_config
from flowdrive_pipeline.train.config import PredictConfig
from flowdrive_pipeline.train.stage import field_extent
from flowdrive_pipeline.workspace import Workspace

RunOption = Annotated[str, typer.Option("--run", help="Run name under data/runs/.")]
Workspace_ = Annotated[Path, typer.Option("--workspace", "-w", help="Workspace root.")]


def predict(
    run: RunOption,
    split: Annotated[str | None, typer.Option("--split", help="Cached split to predict.")] = None,
    figures: Annotated[int | None, typer.Option("--figures", help="PNGs for N scenes.")] = None,
    submission: Annotated[
        bool, typer.Option("--submission", help="Also write navsim's pickle.")
    ] = False,
    batch_size: Annotated[int | None, typer.Option("--batch-size")] = None,
    checkpoint: Annotated[str | None, typer.Option("--checkpoint")] = None,
    seed: Annotated[
        int | None,
        typer.Option("--seed", help="DDIM start noise: one draw, the same for every scene."),
    ] = None,
    tokens: Annotated[
        str | None, typer.Option("--tokens", help="Only these: T1,T2,... or @file.")
    ] = None,
    out: Annotated[
        Path | None, typer.Option("--out", help="Predictions parquet (default: the run's).")
    ] = None,
    workspace: Workspace_ = Path("data"),
) -> None:
    """Predict all modes + scores for a split: data/runs/<run>/predictions/<split>.parquet."""
    from flowdrive_pipeline.cache.dataset import CacheDataset
    from flowdrive_pipeline.predict.stage import run_prediction

    overrides = {
        "split": split,
        "figures": figures,
        "submission": submission or None,
        "batch_size": batch_size,
        "checkpoint": checkpoint,
        "seed": seed,
        "tokens": tokens,
        "out": str(out) if out else None,
    }
    cfg = load_stage_config(PredictConfig, "predict", overrides)
    ws = Workspace.at(workspace)
    run_dir = ws.run_dir(run)
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dataset = CacheDataset(ws, cfg.split)
    written = run_prediction(run_dir, dataset, cfg, device, field_extent(ws, run_dir))
    for name, path in written.items():
        if not name.startswith("figure:"):
            typer.echo(f"{name}: {path}")
    n_fig = sum(name.startswith("figure:") for name in written)
    if n_fig:
        typer.echo(f"figures: {n_fig} under {run_dir / 'figures' / cfg.split}")
