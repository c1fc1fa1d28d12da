"""`flowdrive train`.

flowdrive train --config manifests/experiments/tiny.toml [--run NAME] [--resume] [--dry-run]
flowdrive train --config manifests/experiments/tiny.toml --seeds 0 1 2   # runs tiny-s0, -s1, -s2
torchrun --nproc_per_node=2 -m flowdrive_pipeline.cli train --config ... --run NAME
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated

import torch
import typer

from flowdrive_pipeline.errors import ConfigError
from flowdrive_pipeline.model import build_model, needs_anchors
from flowdrive_pipeline.model.profile import (
    PAPER_R34,
    count_parameters,
    example_batch,
    flops_per_sample,
    image_backbone_figures,
)
from flowdrive_pipeline.train.config import ExperimentConfig, load_experiment
from flowdrive_pipeline.train.stage import train_stage
from flowdrive_pipeline.workspace import Workspace

ConfigOption = Annotated[Path, typer.Option("--config", help="manifests/experiments/<name>.toml")]
Workspace_ = Annotated[Path, typer.Option("--workspace", "-w", help="Workspace root.")]


def _dry_run(config: ExperimentConfig) -> None:
    cfg = config.model
    anchors = torch.zeros(cfg.planner.num_anchors, 8, 2) if needs_anchors(cfg) else None
    model = build_model(cfg, anchors)
    batch = example_batch(cfg, 2)
    typer.echo(
        f"{config.name}: {count_parameters(model) / 1e6:.2f} M parameters, "
        f"{flops_per_sample(model, batch) / 1e9:.3f} GFLOPs/sample inference, "
        f"{flops_per_sample(model, batch, train=True) / 1e9:.3f} GFLOPs/sample train step"
    )
    paper = PAPER_R34
    typer.echo(
        f"image backbone vs the paper's ResNet-34 (He et al. 2016: {paper['params_m']} M params "
        f"with its {paper['fc_params_m']} M classifier, {paper['gmacs_224']} G multiply-adds at "
        "224x224; FlowDrive Sec. 4.2 feeds 2048x512 images):"
    )
    for label, params, gmacs in image_backbone_figures(cfg):
        typer.echo(f"  {label:>24s}: {params:6.2f} M params, {gmacs:8.2f} G multiply-adds")


def parse_seeds(first: list[int] | None, extra: list[str]) -> list[int]:
    """`--seeds 0 1 2`: typer takes the first value, the rest arrive as extra arguments."""
    seeds = list(first or [])
    for arg in extra:
        if not arg.lstrip("-").isdigit() or arg.startswith("--"):
            raise ConfigError(f"train: unexpected argument {arg!r} (only --seeds takes several)")
        seeds.append(int(arg))
    if extra and not first:
        raise ConfigError(f"train: unexpected arguments {extra} (did you mean --seeds?)")
    return list(dict.fromkeys(seeds))


def train(
    ctx: typer.Context,
    config: ConfigOption,
    run: Annotated[
        str | None,
        # --run-name: torchrun's argparse rejects "--run" as an abbreviation of its --run-path
        typer.Option("--run", "--run-name", help="Run name (default: config name)."),
    ] = None,
    resume: Annotated[
        bool, typer.Option("--resume", help="Continue from the last checkpoint.")
    ] = False,
    dry_run: Annotated[
        bool, typer.Option("--dry-run", help="Print params and FLOPs only.")
    ] = False,
    epochs: Annotated[int | None, typer.Option("--epochs")] = None,
    batch_size: Annotated[int | None, typer.Option("--batch-size")] = None,
    max_train_samples: Annotated[int | None, typer.Option("--max-train-samples")] = None,
    anchors_k: Annotated[int | None, typer.Option("--anchors-k")] = None,
    fields: Annotated[
        str | None,
        typer.Option("--fields", help="Fields param-id to train on (default: the split's newest)."),
    ] = None,
    val_fraction: Annotated[
        float | None,
        typer.Option("--val-fraction", help="Held-out part of the train split for validation."),
    ] = None,
    val_split: Annotated[
        str | None, typer.Option("--val-split", help="Validate on this split instead.")
    ] = None,
    seeds: Annotated[
        list[int] | None,
        typer.Option("--seeds", help="Train one run per seed: --seeds 0 1 2 -> <run>-s0 ..."),
    ] = None,
    workspace: Workspace_ = Path("data"),
) -> None:
    """Train FlowDrive (or a baseline); checkpoints and metrics under data/runs/<run>/."""
    seed_list = parse_seeds(seeds, list(ctx.args))
    overrides = {
        "epochs": epochs,
        "batch_size": batch_size,
        "anchors_k": anchors_k,
        "max_train_samples": max_train_samples,
        "fields": fields,
        "val_fraction": val_fraction,
        "val_split": val_split,
    }
    if not seed_list:
        _train_one(config, overrides, run, resume, dry_run, workspace)
        return
    for seed in seed_list:
        name = f"{run or load_experiment(config, overrides).name}-s{seed}"
        _train_one(config, {**overrides, "seed": seed}, name, resume, dry_run, workspace)


def _train_one(
    config: Path,
    overrides: dict,
    run: str | None,
    resume: bool,
    dry_run: bool,
    workspace: Path,
) -> None:
    experiment = load_experiment(config, overrides)
    if dry_run:
        _dry_run(experiment)
        return
    result = train_stage(Workspace.at(workspace), experiment, run or experiment.name, resume)
    if int(os.environ.get("RANK", "0")) != 0:
        return
    if result.skipped:
        typer.echo(f"{result.run_dir}: up to date ({result.summary['step']} steps)")
        return
    last = result.summary["epochs"][-1] if result.summary["epochs"] else {}
    typer.echo(
        f"{result.run_dir}: {result.summary['step']} steps; last epoch "
        f"train {last.get('train/total', float('nan')):.4g}, "
        f"val {last.get('val/total', float('nan')):.4g}"
    )
