"""`flowdrive train` and `flowdrive predict`.

flowdrive train --config manifests/experiments/tiny.toml [--run NAME] [--resume] [--dry-run]
torchrun --nproc_per_node=2 -m flowdrive_pipeline.cli train --config ... --run NAME
flowdrive predict --run NAME --split navtest [--figures 4] [--submission]
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Annotated, Any

import torch
import typer

from flowdrive_pipeline.config import load_stage_config
from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.manifest import Manifest, manifest_fingerprint
from flowdrive_pipeline.model import build_model, needs_anchors, needs_fields
from flowdrive_pipeline.model.profile import count_parameters, example_batch, flops_per_sample
from flowdrive_pipeline.train.config import ExperimentConfig, PredictConfig, load_experiment
from flowdrive_pipeline.train.data import (
    field_statistics,
    fields_grid,
    load_anchors,
    matching_fields,
    preload,
    resolve_fields,
    split_held_out,
    spread_subset,
)
from flowdrive_pipeline.train.figures import BEV_EXTENT
from flowdrive_pipeline.workspace import Workspace

ConfigOption = Annotated[Path, typer.Option("--config", help="manifests/experiments/<name>.toml")]
RunOption = Annotated[str, typer.Option("--run", help="Run name under data/runs/.")]
Workspace_ = Annotated[Path, typer.Option("--workspace", "-w", help="Workspace root.")]


def _datasets(ws: Workspace, config: ExperimentConfig) -> tuple[Any, Any, dict[str, str]]:
    """(train, validation) datasets and the fingerprints of their inputs."""
    from flowdrive_pipeline.cache.dataset import CacheDataset

    cfg = config.train
    inputs = {"cache": manifest_fingerprint(ws.cache_dir(cfg.train_split))}
    fields = val_fields = None
    if needs_fields(config.model):
        fields = resolve_fields(ws, cfg.train_split, cfg.fields)
        inputs["fields"] = manifest_fingerprint(ws.fields_dir(fields))
        cfg.fields = fields  # the resolved id goes into config.toml and the checkpoint
    train = CacheDataset(ws, cfg.train_split, fields=fields)
    val = None
    if cfg.val_split and (ws.cache_dir(cfg.val_split) / "manifest.json").exists():
        try:
            if fields is not None:
                val_fields = matching_fields(ws, cfg.val_split, fields)
            val = CacheDataset(ws, cfg.val_split, fields=val_fields)
        except DataError as exc:  # no fields for the val split: hold out part of train instead
            typer.echo(f"validation on a held-out part of {cfg.train_split} ({exc})")
    if val is None:
        train, val = split_held_out(train, cfg.val_fraction, cfg.seed)
    train = spread_subset(train, cfg.max_train_samples)
    val = spread_subset(val, cfg.max_val_samples)
    if cfg.preload:
        p = config.model.perception
        train = preload(train, p.camera_hw, p.lidar_hw, cfg.num_workers, "preload train")
        val = preload(val, p.camera_hw, p.lidar_hw, cfg.num_workers, "preload val")
    return train, val, inputs


def _fit_flow_config(config: ExperimentConfig, train: Any) -> None:
    """Field grid size and target standardisation from the training data."""
    sample = train[0]
    stats = field_statistics(train)
    config.model.flow = dataclasses.replace(
        config.model.flow, field_hw=tuple(sample["u_risk"].shape), **stats
    )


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
    from flowdrive_pipeline.train.loop import run_training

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
    ws = Workspace.at(workspace)
    run_dir = ws.run_dir(run or experiment.name)
    train_set, val_set, inputs = _datasets(ws, experiment)
    if needs_fields(experiment.model):
        _fit_flow_config(experiment, train_set)
    anchors = None
    if needs_anchors(experiment.model):
        anchors = load_anchors(ws, experiment.train.anchors_k)
        planner = experiment.model.planner  # the number of modes is the number of anchors
        experiment.model.planner = dataclasses.replace(planner, num_anchors=anchors.shape[0])
        inputs["anchors"] = manifest_fingerprint(ws.anchors_dir(experiment.train.anchors_k))
    summary = run_training(experiment, run_dir, train_set, val_set, anchors, resume=resume)
    if torch.distributed.is_initialized():
        torch.distributed.destroy_process_group()
    if int(os.environ.get("RANK", "0")) == 0:
        manifest = Manifest(
            stage="train",
            params=experiment.to_dict(),
            inputs=inputs,
            counts={
                "train_samples": len(train_set),
                "val_samples": len(val_set),
                "steps": summary["step"],
            },
            extra={"epochs": summary["epochs"]},
        )
        manifest.write(run_dir)
        last = summary["epochs"][-1] if summary["epochs"] else {}
        typer.echo(
            f"{run_dir}: {summary['step']} steps; last epoch "
            f"train {last.get('train/total', float('nan')):.4g}, "
            f"val {last.get('val/total', float('nan')):.4g}"
        )


def _field_extent(ws: Workspace, run_dir: Path) -> tuple[float, float, float, float]:
    """The flow-field grid extent of the run's fields (for figures); the BEV extent if unknown."""
    import tomllib

    path = run_dir / "config.toml"
    fields = (
        tomllib.loads(path.read_text()).get("train", {}).get("fields") if path.exists() else None
    )
    try:
        grid = fields_grid(ws, fields) if fields and fields != "auto" else {}
    except DataError:
        grid = {}
    keys = ("x_min", "x_max", "y_min", "y_max")
    return tuple(float(grid[k]) for k in keys) if all(k in grid for k in keys) else BEV_EXTENT


def predict(
    run: RunOption,
    split: Annotated[str | None, typer.Option("--split", help="Cached split to predict.")] = None,
    figures: Annotated[int | None, typer.Option("--figures", help="PNGs for N scenes.")] = None,
    submission: Annotated[
        bool, typer.Option("--submission", help="Also write navsim's pickle.")
    ] = False,
    batch_size: Annotated[int | None, typer.Option("--batch-size")] = None,
    checkpoint: Annotated[str | None, typer.Option("--checkpoint")] = None,
    workspace: Workspace_ = Path("data"),
) -> None:
    """Predict all modes + scores for a split: data/runs/<run>/predictions/<split>.parquet."""
    from flowdrive_pipeline.cache.dataset import CacheDataset
    from flowdrive_pipeline.train.predict import run_prediction

    overrides = {
        "split": split,
        "figures": figures,
        "submission": submission or None,
        "batch_size": batch_size,
        "checkpoint": checkpoint,
    }
    cfg = load_stage_config(PredictConfig, "predict", overrides)
    ws = Workspace.at(workspace)
    run_dir = ws.run_dir(run)
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dataset = CacheDataset(ws, cfg.split)
    written = run_prediction(run_dir, dataset, cfg, device, _field_extent(ws, run_dir))
    for name, path in written.items():
        if not name.startswith("figure:"):
            typer.echo(f"{name}: {path}")
    n_fig = sum(name.startswith("figure:") for name in written)
    if n_fig:
        typer.echo(f"figures: {n_fig} under {run_dir / 'figures' / cfg.split}")
