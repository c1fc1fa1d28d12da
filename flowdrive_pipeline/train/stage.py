"""The train stage: datasets and inputs of an experiment, training, and the run's manifest.

`run_train` is what `flowdrive train` (and `flowdrive sweep`) call. A run whose manifest was
made from the same request (the experiment as configured, plus the fingerprints of its cache,
fields and anchors) is up to date and not trained again, unless `--resume` asks to continue.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
from pathlib import Path
from typing import Any

import torch

from flowdrive_pipeline import atomic
from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.locking import store_lock
from flowdrive_pipeline.manifest import Manifest, manifest_fingerprint, read_manifest, stable_hash
from flowdrive_pipeline.model import needs_anchors, needs_fields
from flowdrive_pipeline.train.config import ExperimentConfig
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
from flowdrive_pipeline.workspace import RunFolder, Workspace


@dataclasses.dataclass(frozen=True)
class TrainResult:
    run_dir: Path
    skipped: bool
    summary: dict[str, Any]


def stage_inputs(ws: Workspace, config: ExperimentConfig) -> dict[str, str]:
    """Fingerprints of everything the run reads; resolves `train.fields` to a param-id."""
    cfg = config.train
    inputs = {"cache": manifest_fingerprint(ws.cache_dir(cfg.train_split))}
    if needs_fields(config.model):
        cfg.fields = resolve_fields(ws, cfg.train_split, cfg.fields)
        inputs["fields"] = manifest_fingerprint(ws.fields_dir(cfg.fields))
    if needs_anchors(config.model):
        inputs["anchors"] = manifest_fingerprint(ws.anchors_dir(cfg.anchors_k))
    return inputs


def training_datasets(ws: Workspace, config: ExperimentConfig) -> tuple[Any, Any]:
    """(train, validation) datasets; validation uses the fields of the same parameters."""
    from flowdrive_pipeline.cache.dataset import CacheDataset

    cfg = config.train
    fields = cfg.fields if needs_fields(config.model) else None
    train = CacheDataset(ws, cfg.train_split, fields=fields)
    val = None
    if cfg.val_split and (ws.cache_dir(cfg.val_split) / "manifest.json").exists():
        try:
            val_fields = matching_fields(ws, cfg.val_split, fields) if fields else None
            val = CacheDataset(ws, cfg.val_split, fields=val_fields)
        except DataError as exc:  # no fields for the val split: hold out part of train instead
            print(f"validation on a held-out part of {cfg.train_split} ({exc})")
    if val is None:
        train, val = split_held_out(train, cfg.val_fraction)  # the same for every seed
    train = spread_subset(train, cfg.max_train_samples)
    val = spread_subset(val, cfg.max_val_samples)
    if cfg.preload:
        p = config.model.perception
        train = preload(train, p.camera_hw, p.lidar_hw, cfg.num_workers, "preload train")
        val = preload(val, p.camera_hw, p.lidar_hw, cfg.num_workers, "preload val")
    return train, val


def fit_flow_config(config: ExperimentConfig, train: Any) -> None:
    """Field grid size and target standardisation from the training data."""
    sample = train[0]
    stats = field_statistics(train)
    config.model.flow = dataclasses.replace(
        config.model.flow, field_hw=tuple(sample["u_risk"].shape), **stats
    )


REQUEST = "request.json"  # beside the checkpoints: the request they were trained for


def run_train(config: ExperimentConfig, ws: Workspace, run: str, resume: bool,
              continue_interrupted: bool = False) -> TrainResult:  # fmt: skip
    """Train `config` as run `run` (skipped when up to date); rank 0 writes the manifest.
    `continue_interrupted` (a plan's train step) resumes from the last checkpoint when it was
    written for the same request, so a killed `flowdrive run` loses at most one epoch.

    Rank 0 holds the run folder's lock throughout, so a second `flowdrive train --run R` (or a
    plan step) started meanwhile fails at once (StoreLocked) instead of interleaving
    checkpoints; the other ranks of the same job write nothing there."""
    rank0 = int(os.environ.get("RANK", "0")) == 0
    with store_lock(ws.run_dir(run), f"train {run}") if rank0 else contextlib.nullcontext():
        return _train(config, ws, run, resume, continue_interrupted)


def _train(config: ExperimentConfig, ws: Workspace, run: str, resume: bool,
           continue_interrupted: bool) -> TrainResult:  # fmt: skip
    from flowdrive_pipeline.train.loop import run_training

    run_dir = ws.run_dir(run)
    last = run_dir / "checkpoints" / "last.pt"  # train/loop.py LAST
    if resume and not last.exists():
        raise DataError(last, "--resume: no checkpoint to resume from "
                              "(check --run, or drop --resume to train from scratch)")
    inputs = stage_inputs(ws, config)
    request = stable_hash({"experiment": config.to_dict(), "inputs": inputs})
    existing = read_manifest(run_dir) if (run_dir / "manifest.json").exists() else None
    if not resume and existing is not None and existing.extra.get("request") == request:
        return TrainResult(run_dir, True, {"step": existing.counts.get("steps", 0)})
    recorded = last.parent / REQUEST
    if continue_interrupted and last.exists() and recorded.exists():
        resume = resume or recorded.read_text() == request
    if int(os.environ.get("RANK", "0")) == 0 and not resume:  # a checkpoint of another request
        last.unlink(missing_ok=True)                           # is never continued
        atomic.write_text(recorded, request)
    train_set, val_set = training_datasets(ws, config)
    if needs_fields(config.model):
        fit_flow_config(config, train_set)
    anchors = None
    if needs_anchors(config.model):
        anchors = load_anchors(ws, config.train.anchors_k)
        planner = config.model.planner  # the number of modes is the number of anchors
        config.model.planner = dataclasses.replace(planner, num_anchors=anchors.shape[0])
    summary = run_training(config, run_dir, train_set, val_set, anchors, resume=resume)
    if torch.distributed.is_initialized():
        torch.distributed.destroy_process_group()
    if int(os.environ.get("RANK", "0")) == 0:
        counts = {"train_samples": len(train_set), "val_samples": len(val_set),
                  "steps": summary["step"]}  # fmt: skip
        extra = {"epochs": summary["epochs"], "request": request}
        Manifest("train", config.to_dict(), inputs, counts=counts, extra=extra).write(run_dir)
    return TrainResult(run_dir, False, summary)


def field_extent(ws: Workspace, run_dir: Path) -> tuple[float, float, float, float]:
    """The flow-field grid extent of the run's fields (for figures); the BEV extent if unknown."""
    import tomllib

    path = RunFolder(run_dir).config_toml
    fields = (
        tomllib.loads(path.read_text()).get("train", {}).get("fields") if path.exists() else None
    )
    try:
        grid = fields_grid(ws, fields) if fields and fields != "auto" else {}
    except DataError:
        grid = {}
    keys = ("x_min", "x_max", "y_min", "y_max")
    return tuple(float(grid[k]) for k in keys) if all(k in grid for k in keys) else BEV_EXTENT
