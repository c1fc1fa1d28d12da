"""The predict stage: a trained run over a cached split -> predictions parquet, navsim-style
submission pickle, figures.

    written = run_predict(PredictConfig(split="navtest"), Workspace.at("data"), "tiny")

The model and its config come from the checkpoint alone (`torch.load(weights_only=True)`).
Inference is deterministic per scene: every scene starts DDIM from the same (K, 8, 2) noise of
`--seed` (`model.diffusion.start_noise`), so a plan depends on the scene and the seed only, not on
the batch it falls in or on which tokens (`--tokens`) are predicted.
The submission pickle is navsim's: its trajectories unpickle as navsim's own `Trajectory`
objects (predict/submission.py writes them without importing navsim).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Subset
from tqdm import tqdm

from flowdrive_pipeline import atomic
from flowdrive_pipeline.config import check_numbers
from flowdrive_pipeline.errors import ConfigError
from flowdrive_pipeline.model import build_model
from flowdrive_pipeline.model.config import PlannerConfig
from flowdrive_pipeline.model.diffusion import start_noise
from flowdrive_pipeline.predict.perception import (
    PerceptionRecorder,
    perception_paths,
    with_field_targets,
)
from flowdrive_pipeline.predict.selection import select_plans
from flowdrive_pipeline.predict.sensors import check_mode, predictions_name, with_sensors
from flowdrive_pipeline.predict.submission import SubmissionInfo, submission_bytes
from flowdrive_pipeline.predictions import write_predictions
from flowdrive_pipeline.train.checkpoint import load_checkpoint
from flowdrive_pipeline.train.config import ExperimentConfig, experiment_from_dict
from flowdrive_pipeline.train.data import collate, to_device
from flowdrive_pipeline.train.figures import BEV_EXTENT, scene_figure
from flowdrive_pipeline.train.stage import field_extent
from flowdrive_pipeline.workspace import RunFolder, Workspace


@dataclass
class PredictConfig:
    """`flowdrive predict` settings (defaults: stages/predict.toml [params])."""

    split: str = "navtest"
    batch_size: int = 16
    checkpoint: str = "last.pt"  # file under data/runs/<run>/checkpoints/
    figures: int = 0  # PNGs for the first N scenes
    submission: bool = False  # also write navsim's submission pickle
    team_name: str = "flowdrive"
    authors: str = "anonymous"
    email: str = "none"
    institution: str = "none"
    country: str = "none"
    seed: int = 0  # DDIM start noise: one (K, 8, 2) draw of this seed, shared by every scene
    num_workers: int = 0
    tokens: str = ""  # predict only these: "T1,T2,..." or "@file" (one per line); "" = all
    out: str = ""  # predictions parquet path; "" = runs/<run>/predictions/<split>.parquet
    # camera and LiDAR as cached ("real"), all zeros ("zeroed") or another scene's ("shuffled");
    # predict/sensors.py. A variant writes runs/<run>/predictions/<split>-sensors-<mode>.parquet
    sensors: str = "real"

    def validate(self) -> None:
        check_numbers(self, "predict", non_negative=("seed", "num_workers"))
        check_mode(self.sensors)
        if self.batch_size < 1 or self.figures < 0:
            raise ConfigError("predict.batch_size must be >= 1 and figures >= 0")


def load_trained_model(
    checkpoint: Path, device: torch.device
) -> tuple[torch.nn.Module, ExperimentConfig]:
    """The model of a checkpoint, in eval mode, built from the config stored in it."""
    ckpt = load_checkpoint(checkpoint, device)
    config = experiment_from_dict(ckpt["config"], str(checkpoint))
    model = build_model(config.model, ckpt["model"].get("anchors"))
    model.load_state_dict(ckpt["model"])
    return model.to(device).eval(), config


def predict_dataset(
    model: torch.nn.Module,
    dataset: Dataset,
    cfg: PredictConfig,
    device: torch.device,
    keep: int = 0,
) -> dict[str, Any]:
    """All modes and scores for every sample; the first `keep` samples' inputs for figures;
    the per-scene perception counts (`perception`, a PerceptionRecorder)."""
    loader = DataLoader(
        dataset,
        batch_size=cfg.batch_size,
        collate_fn=collate,
        num_workers=cfg.num_workers,
        generator=torch.Generator().manual_seed(cfg.seed),
    )
    planner = getattr(model.cfg, "planner", None)
    noise = start_noise(planner.num_anchors, cfg.seed).to(device) if planner else None
    tokens: list[str] = []
    poses, scores, kept = [], [], []
    perception = PerceptionRecorder(model)  # catches predict()'s perception outputs
    for batch in tqdm(loader, desc="predict", dynamic_ncols=True):
        batch = to_device(batch, device)
        out = model.predict(batch, noise)  # the same start noise for every scene
        perception.update(batch, out)
        tokens += list(batch["token"])
        poses.append(out["poses"].float().cpu().numpy())  # (B, K, 8, 3)
        scores.append(out["scores"].float().cpu().numpy())  # (B, K)
        for i in range(len(batch["token"])):
            if len(kept) < keep:
                kept.append(_figure_inputs(batch, out, i))
    perception.close()
    return {
        "tokens": tokens,
        "poses": np.concatenate(poses),
        "scores": np.concatenate(scores),
        "figures": kept,
        "perception": perception,
    }


def parse_tokens(spec: str) -> list[str]:
    """`--tokens`: "T1,T2,..." or "@file" (one token per line; blank lines and # comments
    skipped) -> tokens in the given order, duplicates dropped."""
    if spec.startswith("@"):
        path = Path(spec[1:])
        if not path.is_file():
            raise ConfigError(f"--tokens {spec}: file {path} not found")
        lines = [line.split("#", 1)[0].strip() for line in path.read_text().splitlines()]
        tokens = [line for line in lines if line]
    else:
        tokens = [t.strip() for t in spec.split(",") if t.strip()]
    if not tokens:
        raise ConfigError(f"--tokens {spec!r}: no tokens given")
    return list(dict.fromkeys(tokens))


def dataset_tokens(dataset: Dataset) -> list[str]:
    """Token of every sample; a CacheDataset answers from its index without reading sensors."""
    if hasattr(dataset, "tokens_all") and hasattr(dataset, "rows"):
        return [dataset.tokens_all[row] for row in dataset.rows]
    return [dataset[i]["token"] for i in range(len(dataset))]


def token_subset(dataset: Dataset, tokens: list[str]) -> Subset:
    """The samples of `tokens` (in that order); a token the split lacks is a ConfigError."""
    index = {token: i for i, token in enumerate(dataset_tokens(dataset))}
    missing = [t for t in tokens if t not in index]
    if missing:
        raise ConfigError(
            f"--tokens: {len(missing)} token(s) not among the valid cached scenes of the split "
            f"(first {missing[0]})"
        )
    return Subset(dataset, [index[t] for t in tokens])


def _figure_inputs(batch: dict[str, Any], out: dict[str, Any], i: int) -> dict[str, Any]:
    item = {
        "token": batch["token"][i],
        "camera": batch["camera"][i].cpu().numpy(),
        "lidar": batch["lidar_bev"][i, 0].float().cpu().numpy(),
        "gt": batch["trajectory"][i].cpu().numpy() if "trajectory" in batch else None,
        "poses": out["poses"][i].float().cpu().numpy(),
        "scores": out["scores"][i].float().cpu().numpy(),
    }
    item["fields"] = out["fields"][i].float().cpu().numpy() if "fields" in out else None
    semantic = batch.get("bev_semantic")
    item["semantic"] = semantic[i].cpu().numpy() if semantic is not None else None
    return item


def run_prediction(
    run_dir: Path,
    dataset: Dataset,
    cfg: PredictConfig,
    device: torch.device,
    field_extent: tuple[float, float, float, float] = BEV_EXTENT,
) -> dict[str, Path]:
    """Predict `dataset` (or its `cfg.tokens`) with the run's checkpoint; write parquet to
    `cfg.out` or runs/<run>/predictions/<name>.parquet (+ pickle, + figures), <name> the split
    or, with `cfg.sensors` other than "real", `<split>-sensors-<mode>`."""
    folder = RunFolder(run_dir)
    model, experiment = load_trained_model(folder.checkpoint(cfg.checkpoint), device)
    name = predictions_name(cfg.split, cfg.sensors)
    dataset = with_sensors(dataset, cfg.sensors)  # over the whole split, before --tokens
    variant = dataset if cfg.sensors != "real" else None
    if cfg.tokens:
        dataset = token_subset(dataset, parse_tokens(cfg.tokens))
    result = predict_dataset(model, dataset, cfg, device, keep=cfg.figures)
    planner = experiment.model.planner
    poses, scores, selected = select_plans(result["poses"], result["scores"], planner.selection,
                                           planner.selection_temperature)  # fmt: skip
    written = {"predictions": Path(cfg.out) if cfg.out else folder.predictions(name)}
    write_predictions(written["predictions"], result["tokens"], poses, scores, selected)
    if variant is not None:  # what the model was fed instead, beside the predictions
        written["sensors"] = sensors_record_path(written["predictions"])
        atomic.write_json(written["sensors"], variant.record(dataset_tokens(variant)))
    if cfg.submission:
        chosen = poses[np.arange(len(selected)), selected]  # (T, 8, 3)
        written["submission"] = (
            Path(cfg.out).with_name(Path(cfg.out).stem + "_submission.pkl")
            if cfg.out
            else folder.submission(name)
        )
        info = SubmissionInfo(
            team_name=cfg.team_name,
            authors=[a.strip() for a in cfg.authors.split(",")],
            email=cfg.email,
            institution=cfg.institution,
            country=cfg.country,
        )
        atomic.write_bytes(
            written["submission"], submission_bytes(result["tokens"], chosen, info)
        )
    written.update(result["perception"].write(*perception_paths(run_dir, name, cfg.out)))
    written.update(write_figures(folder, name, result["figures"], planner, field_extent))
    return written


def write_figures(folder: RunFolder, name: str, figures: list[dict[str, Any]],
                  planner: PlannerConfig,
                  field_extent: tuple[float, float, float, float]) -> dict[str, Path]:  # fmt: skip
    """One scene figure per kept sample, the plan chosen by the planner's selection rule."""
    written = {}
    for item in figures:
        poses, scores, selected = select_plans(
            item["poses"][None], item["scores"][None], planner.selection,
            planner.selection_temperature)  # fmt: skip
        path = folder.figures_dir(name) / f"{item['token']}.png"
        scene_figure(path, item["token"], item["camera"], item["lidar"], poses[0],
                     np.nan_to_num(scores[0]), int(selected[0]), item["gt"], item["fields"],
                     field_extent, semantic=item["semantic"])  # fmt: skip
        written[f"figure:{item['token']}"] = path
    return written


def sensors_record_path(predictions: Path) -> Path:
    """`<stem>.sensors.json` beside a sensor-ablation predictions parquet."""
    return predictions.with_name(predictions.stem + ".sensors.json")


def run_predict(config: PredictConfig, workspace: Workspace, run: str) -> dict[str, Path]:
    """Predict the cached split `config.split` with run `run` (on a GPU when there is one)."""
    from flowdrive_pipeline.cache.dataset import CacheDataset

    run_dir = workspace.run_dir(run)
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dataset = with_field_targets(CacheDataset(workspace, config.split), workspace, config.split,
                                 run_dir)  # fmt: skip
    return run_prediction(run_dir, dataset, config, device, field_extent(workspace, run_dir))
