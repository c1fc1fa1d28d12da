"""`flowdrive train`.

flowdrive train --config manifests/experiments/tiny.toml [--run NAME] [--resume] [--dry-run]
torchrun --nproc_per_node=2 -m flowdrive_pipeline.cli train --config ... --run NAME
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated

import torch
import typer

from flowdrive_pipeline.model import build_model, needs_anchors
from flowdrive_pipeline.model.profile import count_parameters, example_batch, flops_per_sample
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


def train(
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
    workspace: Workspace_ = Path("data"),
) -> None:
    """Train FlowDrive (or a baseline); checkpoints and metrics under data/runs/<run>/."""
    overrides = {
        "epochs": epochs,
        "batch_size": batch_size,
        "anchors_k": anchors_k,
        "max_train_samples": max_train_samples,
        "fields": fields,
    }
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

