"""The training loop (nanoGPT train.py shape): setup, resume, then one linear loop per epoch.

DDP is one branch: `torchrun` sets RANK / WORLD_SIZE / LOCAL_RANK; gloo on CPU, nccl on GPU;
rank 0 writes every file. Resume restores model, optimizer, scheduler, step and every rank's RNG
states, and the sampler restarts the epoch's permutation at the next batch, so N steps in one go
and N/2 + resume N/2 give the same weights on CPU.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, Dataset
from tqdm import tqdm

from flowdrive_pipeline import atomic
from flowdrive_pipeline.errors import ConfigError
from flowdrive_pipeline.model import build_model
from flowdrive_pipeline.model.perception_metrics import PerceptionTally, scene_counts
from flowdrive_pipeline.train.checkpoint import (
    load_checkpoint,
    restore_rng,
    rng_state,
    save_checkpoint,
)
from flowdrive_pipeline.train.config import (
    ExperimentConfig,
    TrainConfig,
    experiment_from_dict,
    to_toml,
)
from flowdrive_pipeline.train.data import EpochSampler, InMemory, collate, to_device
from flowdrive_pipeline.train.distributed import Distributed, autocast, setup_distributed
from flowdrive_pipeline.workspace import RunFolder

LAST = "last.pt"


def lr_factor(step: int, warmup: int, total: int, min_ratio: float) -> float:
    """Linear warmup to 1, then cosine to min_ratio at `total` (DiffusionDrive WarmupCosLR)."""
    if step < warmup:
        return (step + 1) / warmup
    progress = min(1.0, (step - warmup) / max(1, total - warmup))
    return min_ratio + (1.0 - min_ratio) * 0.5 * (1.0 + math.cos(math.pi * progress))


def make_optimizer(model: torch.nn.Module, cfg: TrainConfig, total_steps: int):
    # foreach: one batched kernel per update instead of ~10 per parameter tensor (torch's CPU
    # default is the per-tensor loop); the same arithmetic, so the same weights bit for bit
    optimizer = torch.optim.AdamW(
        model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay, foreach=True
    )
    ratio = cfg.min_lr / cfg.lr
    scheduler = torch.optim.lr_scheduler.LambdaLR(
        optimizer, lambda s: lr_factor(s, cfg.warmup_steps, total_steps, ratio)
    )
    return optimizer, scheduler


def optimizer_step(
    net: torch.nn.Module, loss: torch.Tensor, optimizer: torch.optim.Optimizer, scheduler: Any,
    grad_clip: float,
) -> None:
    """One update: backward, gradient-norm clip (when > 0), optimizer and schedule step."""
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    if grad_clip > 0:
        torch.nn.utils.clip_grad_norm_(net.parameters(), grad_clip)
    optimizer.step()
    scheduler.step()


COMMAND_DIMS = 4  # status = driving command (4), velocity (2), acceleration (2)


def drop_status(batch: dict[str, Any], probability: float) -> dict[str, Any]:
    """The batch with each sample's ego velocity and acceleration zeroed with `probability`
    (`train.status_dropout`; the torch RNG, so a resumed run draws the same)."""
    if probability <= 0:
        return batch
    status = batch["status"]  # (B, 8)
    keep = (torch.rand(status.shape[0], 1, device=status.device) >= probability).to(status)
    dynamics = status[:, COMMAND_DIMS:] * keep  # (B, 4)
    return {**batch, "status": torch.cat([status[:, :COMMAND_DIMS], dynamics], dim=1)}


def loader_workers(dataset: Dataset, cfg: TrainConfig) -> int:
    """Loader processes: none for a preloaded (in-memory) split."""
    return 0 if isinstance(dataset, InMemory) else cfg.num_workers


def predicted_fields(model: torch.nn.Module, out: dict[str, Any]) -> torch.Tensor | None:
    """The forward's flow fields (B, 2, Hf, Wf) in field units, or None without a flow head."""
    flow = getattr(model, "flow", None)
    return flow.destandardise(out["fields"].float()) if flow is not None else None


def json_number(value: float) -> float | None:
    """A metric as metrics.jsonl holds it: null where undefined (NaN is not JSON)."""
    return None if value != value else value


def validation_loss(model: torch.nn.Module, dataset: Dataset, cfg: TrainConfig, dd: Distributed):
    """Mean loss parts over `dataset`, with its own seeded RNG (the training RNG is untouched),
    and the perception metrics of the same forward passes (model/perception_metrics.py: the
    exact aggregate over the held-out scenes; absent for what the model does not output)."""
    loader = DataLoader(
        dataset,
        batch_size=cfg.batch_size,
        collate_fn=collate,
        num_workers=loader_workers(dataset, cfg),
        generator=torch.Generator().manual_seed(cfg.seed),
    )
    sums: dict[str, float] = {}
    count = 0
    perception = PerceptionTally()
    model.eval()
    with torch.random.fork_rng(devices=[dd.device] if dd.device.type == "cuda" else []):
        torch.manual_seed(cfg.seed + 1)
        with torch.no_grad():
            for batch in loader:
                batch = to_device(batch, dd.device)
                with autocast(dd.device, cfg.amp):
                    out = model(batch)
                    losses = model.compute_loss(out, batch)
                counts = scene_counts(out, batch, predicted_fields(model, out))
                perception.add(list(batch["token"]), counts)
                n = len(batch["token"])
                for k, v in losses.items():
                    sums[k] = sums.get(k, 0.0) + float(v) * n
                count += n
    model.train()
    metrics = {k: json_number(v) for k, v in perception.metrics().items()}
    return {**{k: v / max(count, 1) for k, v in sums.items()}, **metrics}


class MetricsLog:
    """metrics.jsonl in the run folder, rank 0 only; on resume, rows past the step are dropped."""

    def __init__(self, path: Path, enabled: bool, resume_step: int | None) -> None:
        self.path, self.enabled = path, enabled
        if enabled and resume_step is not None and path.exists():
            rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
            kept = [r for r in rows if r.get("step", 0) <= resume_step]
            atomic.write_text(path, "".join(json.dumps(r) + "\n" for r in kept))
        elif enabled and resume_step is None and path.exists():
            path.unlink()

    def write(self, row: dict[str, Any]) -> None:
        if self.enabled:
            with open(self.path, "a") as f:
                f.write(json.dumps(row) + "\n")


@dataclass
class Trainer:
    """What one training run holds; `save` and `train_epoch` read it."""

    config: ExperimentConfig
    run_dir: Path
    dd: Distributed
    model: torch.nn.Module  # the raw model (compute_loss, state_dict)
    net: torch.nn.Module  # the model as called: the DDP wrapper when world > 1
    optimizer: torch.optim.Optimizer
    scheduler: Any
    log: MetricsLog
    step: int = 0

    def save(self, name: str = LAST) -> None:
        """Checkpoint (collective under DDP: every rank's RNG state is gathered to rank 0)."""
        states = [rng_state()]
        if self.dd.world > 1:
            states = [None] * self.dd.world
            dist.all_gather_object(states, rng_state())
        if self.dd.is_main:
            save_checkpoint(
                RunFolder(self.run_dir).checkpoint(name),
                model=self.model.state_dict(),
                optimizer=self.optimizer.state_dict(),
                scheduler=self.scheduler.state_dict(),
                rng=states,
                step=self.step,
                config=self.config.to_dict(),
            )

    def train_epoch(self, loader: DataLoader, bar: tqdm) -> dict[str, float]:
        """Steps over `loader` until it ends or `stop_after_steps`; returns the mean loss parts."""
        cfg, sums, count = self.config.train, {}, 0
        tic = time.perf_counter()
        for batch in loader:
            batch = drop_status(to_device(batch, self.dd.device), cfg.status_dropout)
            with autocast(self.dd.device, cfg.amp):
                losses = self.model.compute_loss(self.net(batch), batch)
            optimizer_step(self.net, losses["total"], self.optimizer, self.scheduler, cfg.grad_clip)
            self.step += 1
            parts = {k: float(v.detach()) for k, v in losses.items()}
            for k, v in parts.items():
                sums[k] = sums.get(k, 0.0) + v
            count += 1
            bar.update(1)
            bar.set_postfix({k: f"{v:.3g}" for k, v in parts.items()}, refresh=False)
            if self.step % cfg.log_every == 0:
                rate = count * cfg.batch_size * self.dd.world / (time.perf_counter() - tic)
                lr = self.scheduler.get_last_lr()[0]
                self.log.write(
                    {
                        "step": self.step,
                        "lr": lr,
                        "samples_per_s": rate,
                        **{f"loss/{k}": v for k, v in parts.items()},
                    }
                )
            if cfg.checkpoint_every and self.step % cfg.checkpoint_every == 0:
                self.save()
            if cfg.stop_after_steps and self.step >= cfg.stop_after_steps:
                break
        return {k: v / max(count, 1) for k, v in sums.items()}


def build_trainer(
    config: ExperimentConfig,
    run_dir: Path,
    anchors: torch.Tensor | None,
    steps_per_epoch: int,
    resume: bool,
) -> Trainer:
    """Model, optimizer and scheduler; from the last checkpoint when resuming."""
    dd = setup_distributed()
    last = RunFolder(run_dir).checkpoint(LAST)
    ckpt = load_checkpoint(last, dd.device) if resume and last.exists() else None
    if ckpt is not None:  # the architecture comes from the checkpoint, never from today's file
        saved = experiment_from_dict(ckpt["config"], str(last))
        config = ExperimentConfig(name=saved.name, model=saved.model, train=config.train)
        anchors = ckpt["model"].get("anchors", anchors)
    torch.manual_seed(config.train.seed)
    model = build_model(config.model, anchors).to(dd.device)
    total = config.train.epochs * steps_per_epoch
    optimizer, scheduler = make_optimizer(model, config.train, total)
    step = 0
    if ckpt is not None:
        model.load_state_dict(ckpt["model"])
        optimizer.load_state_dict(ckpt["optimizer"])
        scheduler.load_state_dict(ckpt["scheduler"])
        step = int(ckpt["step"])
        restore_rng(ckpt["rng"][dd.rank])
    else:
        torch.manual_seed(config.train.seed + 1000 * (dd.rank + 1))  # per-rank training noise
    net = model
    if dd.world > 1:
        net = DistributedDataParallel(
            model, device_ids=[dd.device] if dd.device.type == "cuda" else None
        )
    log = MetricsLog(RunFolder(run_dir).metrics_log, dd.is_main,
                     step if ckpt is not None else None)
    return Trainer(config, run_dir, dd, model, net, optimizer, scheduler, log, step)


def run_training(
    config: ExperimentConfig,
    run_dir: Path,
    train_set: Dataset,
    val_set: Dataset,
    anchors: torch.Tensor | None = None,
    resume: bool = False,
    progress: bool = True,
) -> dict[str, Any]:
    """Train `config` on `train_set`; per-epoch validation on `val_set`; returns a summary."""
    threads = torch.get_num_threads()
    if config.train.threads:
        torch.set_num_threads(config.train.threads)
    try:
        return _train(config, run_dir, train_set, val_set, anchors, resume, progress)
    finally:
        torch.set_num_threads(threads)


def fit_batch_to_set(config: ExperimentConfig, samples: int, world: int) -> ExperimentConfig:
    """`config` with its batch cut to the training set when the set is smaller than one batch
    per rank (a small world's navtrain under a preset made for a large one): one step per epoch
    over every sample instead of none. The cut batch is the one written to the run's config.toml
    and printed; a set smaller than the ranks is refused."""
    batch = config.train.batch_size
    if samples >= batch * world:
        return config
    if samples < world:
        raise ConfigError(f"{samples} training samples < {world} ranks")
    fitted = samples // world
    print(f"train {config.name}: {samples} training samples < batch_size {batch} x {world} "
          f"rank(s); training with batch_size {fitted}", flush=True)
    return dataclasses.replace(config, train=dataclasses.replace(config.train, batch_size=fitted))


def _train(
    config: ExperimentConfig,
    run_dir: Path,
    train_set: Dataset,
    val_set: Dataset,
    anchors: torch.Tensor | None,
    resume: bool,
    progress: bool,
) -> dict[str, Any]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    config = fit_batch_to_set(config, len(train_set), world)
    cfg = config.train
    sampler = EpochSampler(len(train_set), cfg.batch_size, cfg.seed, rank, world)
    per_epoch = sampler.batches_per_epoch()
    tr = build_trainer(config, run_dir, anchors, per_epoch, resume)
    if tr.dd.is_main:
        atomic.write_text(RunFolder(run_dir).config_toml, to_toml(tr.config.to_dict()))
    bar = tqdm(
        total=cfg.epochs * per_epoch,
        initial=tr.step,
        disable=not (progress and tr.dd.is_main),
        desc=f"train {config.name}",
        dynamic_ncols=True,
    )
    history = []
    for epoch in range(tr.step // per_epoch, cfg.epochs):
        sampler.set_epoch(epoch, tr.step - epoch * per_epoch)
        loader = DataLoader(
            train_set,
            batch_size=cfg.batch_size,
            sampler=sampler,
            # its own generator: a DataLoader iterator otherwise draws from the global RNG,
            # which would make a resumed run differ from a straight one
            generator=torch.Generator().manual_seed(cfg.seed + epoch),
            collate_fn=collate,
            num_workers=loader_workers(train_set, cfg),
        )
        train_means = tr.train_epoch(loader, bar)
        if tr.step < (epoch + 1) * per_epoch:  # stopped mid-epoch
            tr.save()
            break
        val = validation_loss(tr.model, val_set, cfg, tr.dd) if tr.dd.is_main else {}
        row = {
            "epoch": epoch + 1,
            "step": tr.step,
            **{f"train/{k}": v for k, v in train_means.items()},
            **{f"val/{k}": v for k, v in val.items()},
        }
        tr.log.write(row)
        history.append(row)
        tr.save()
        if cfg.stop_after_steps and tr.step >= cfg.stop_after_steps:
            break
    bar.close()
    return {"step": tr.step, "epochs": history, "model": tr.model}
