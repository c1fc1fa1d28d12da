"""Training loop: schedule, sampler, metrics, checkpoint + resume exactness."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from flowdrive_pipeline.model import build_model
from flowdrive_pipeline.train.checkpoint import load_checkpoint
from flowdrive_pipeline.train.config import ExperimentConfig, TrainConfig
from flowdrive_pipeline.train.data import EpochSampler
from flowdrive_pipeline.train.loop import lr_factor, make_optimizer, optimizer_step, run_training
from tests.model.fakes import FakeCache, fake_anchors, fake_batch, micro_config


def micro_experiment(**train) -> ExperimentConfig:
    defaults = dict(
        epochs=2, batch_size=2, warmup_steps=2, log_every=1, max_val_samples=2, threads=1
    )
    return ExperimentConfig(
        name="micro", model=micro_config(), train=TrainConfig(**{**defaults, **train})
    )


def test_lr_warmup_then_cosine() -> None:
    assert lr_factor(0, 4, 20, 0.0) == 0.25
    assert lr_factor(3, 4, 20, 0.0) == 1.0
    assert lr_factor(4, 4, 20, 0.0) == 1.0
    assert abs(lr_factor(12, 4, 20, 0.0) - 0.5) < 1e-9  # half-way through the cosine
    assert abs(lr_factor(20, 4, 20, 0.1) - 0.1) < 1e-9


def test_epoch_sampler_shards_and_restarts_mid_epoch() -> None:
    full = list(EpochSampler(10, 2, seed=3))
    assert len(full) == 10 and sorted(full) == list(range(10))
    late = EpochSampler(10, 2, seed=3)
    late.set_epoch(0, start_batch=2)
    assert list(late) == full[4:]
    ranks = [list(EpochSampler(10, 2, seed=3, rank=r, world=2)) for r in range(2)]
    assert len(ranks[0]) == len(ranks[1]) == 4  # 10 // (2 x 2) batches each
    assert not set(ranks[0]) & set(ranks[1])
    other = EpochSampler(10, 2, seed=3)
    other.set_epoch(1)
    assert list(other) != full


@pytest.fixture(scope="module")
def data() -> tuple[FakeCache, FakeCache]:
    return FakeCache(8), FakeCache(2)


def test_optimizer_gives_the_weights_of_the_per_tensor_adamw() -> None:
    """make_optimizer's batched (foreach) AdamW against torch's per-tensor loop: same bits."""
    cfg = micro_experiment().train
    batch = fake_batch(2)
    weights = []
    for foreach in (True, False):
        torch.manual_seed(0)
        model = build_model(micro_config(), fake_anchors())
        optimizer, scheduler = make_optimizer(model, cfg, total_steps=4)
        assert optimizer.defaults["foreach"] is True
        if not foreach:  # the same optimizer with torch's CPU default
            for group in optimizer.param_groups:
                group["foreach"] = False
        torch.manual_seed(1)
        for _ in range(2):
            loss = model.compute_loss(model(batch), batch)["total"]
            optimizer_step(model, loss, optimizer, scheduler, cfg.grad_clip)
        weights.append(model.state_dict())
    for key, value in weights[0].items():
        assert torch.equal(value, weights[1][key]), key


def test_resume_continues_exactly(tmp_path: Path, data) -> None:
    train, val = data
    straight = run_training(
        micro_experiment(), tmp_path / "a", train, val, fake_anchors(), progress=False
    )
    assert straight["step"] == 8
    half = run_training(
        micro_experiment(stop_after_steps=3),
        tmp_path / "b",
        train,
        val,
        fake_anchors(),
        progress=False,
    )
    assert half["step"] == 3
    resumed = run_training(
        micro_experiment(), tmp_path / "b", train, val, fake_anchors(), resume=True, progress=False
    )
    assert resumed["step"] == 8
    a = load_checkpoint(tmp_path / "a" / "checkpoints" / "last.pt")["model"]
    b = load_checkpoint(tmp_path / "b" / "checkpoints" / "last.pt")["model"]
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), key
    rows_a = [json.loads(x) for x in (tmp_path / "a" / "metrics.jsonl").read_text().splitlines()]
    rows_b = [json.loads(x) for x in (tmp_path / "b" / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows_a] == [r["step"] for r in rows_b]
    epochs = [r for r in rows_a if "epoch" in r]
    assert [r["epoch"] for r in epochs] == [1, 2]
    assert {"val/total", "train/total", "val/flow", "train/anchor"} <= set(epochs[0])
    assert epochs[1]["val/total"] == [r for r in rows_b if "epoch" in r][1]["val/total"]


def test_checkpoint_is_self_describing(tmp_path: Path, data) -> None:
    train, val = data
    run_training(
        micro_experiment(epochs=1), tmp_path / "c", train, val, fake_anchors(), progress=False
    )
    ckpt = load_checkpoint(tmp_path / "c" / "checkpoints" / "last.pt")  # weights_only=True
    assert {"model", "optimizer", "scheduler", "rng", "step", "config"} <= set(ckpt)
    assert ckpt["config"]["model"]["perception"]["d_model"] == 32
    assert torch.equal(ckpt["model"]["anchors"], fake_anchors())
    assert (tmp_path / "c" / "config.toml").exists()


def test_training_reduces_the_loss(tmp_path: Path) -> None:
    """Fitting 4 fixed samples: the last epoch's training loss is below the first's."""
    train = FakeCache(4)
    summary = run_training(
        micro_experiment(epochs=6, lr=2e-3),
        tmp_path / "d",
        train,
        train,
        fake_anchors(),
        progress=False,
    )
    first, last = summary["epochs"][0], summary["epochs"][-1]
    assert last["train/traj"] < first["train/traj"]
    assert last["train/total"] < first["train/total"]


class WithPedestrians(torch.utils.data.Dataset):
    """FakeCache samples with the cache's pedestrian targets: two walkers 5 m ahead."""

    def __init__(self, base: FakeCache) -> None:
        self.base = base

    def __len__(self) -> int:
        return len(self.base)

    def __getitem__(self, index: int) -> dict:
        states, labels = torch.zeros(16, 5), torch.zeros(16, dtype=torch.bool)
        states[:2, :2] = torch.tensor([[5.0, 2.0], [5.0, -2.0]])
        labels[:2] = True
        return {**self.base[index], "pedestrian_states": states, "pedestrian_labels": labels,
                "pedestrian_velocity": torch.zeros(16, 2)}  # fmt: skip


def epoch_row(run_dir: Path) -> dict:
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    return next(r for r in rows if "epoch" in r)


def test_each_epoch_logs_the_perception_metrics_of_the_held_out_set(tmp_path: Path) -> None:
    from dataclasses import replace

    from flowdrive_pipeline.model.perception_metrics import BEV_CLASSES

    config = micro_experiment(epochs=1)
    config.model.perception = replace(config.model.perception, num_pedestrians=4)
    data = WithPedestrians(FakeCache(4))
    run_training(config, tmp_path / "p", data, data, fake_anchors(), progress=False)
    epoch = epoch_row(tmp_path / "p")
    names = {f"val/det_{m}_{c}" for m in ("precision", "recall") for c in ("vehicle", "pedestrian")}
    names |= {f"val/bev_iou_{c}" for c in BEV_CLASSES} | {"val/bev_miou"}
    names |= {"val/field_mae_risk", "val/field_mae_lane", "val/total", "val/seg"}
    assert names <= set(epoch)
    assert 0.0 <= epoch["val/det_recall_pedestrian"] <= 1.0
    assert 0.0 <= epoch["val/bev_miou"] <= 1.0
    assert epoch["val/field_mae_lane"] > epoch["val/field_mae_risk"] > 0.0  # lane: 100x scale
    # the vehicle head without pedestrians: their metrics are absent, not zero
    run_training(micro_experiment(epochs=1), tmp_path / "q", FakeCache(4), FakeCache(2),
                 fake_anchors(), progress=False)  # fmt: skip
    epoch = epoch_row(tmp_path / "q")
    assert "val/det_recall_vehicle" in epoch and "val/det_recall_pedestrian" not in epoch


def test_a_set_smaller_than_one_batch_trains_on_all_of_it_at_once(tmp_path: Path, data) -> None:
    """A small world's navtrain under a preset's batch: one step per epoch over every sample,
    the batch actually used written to the run's config.toml."""
    train, val = data  # 8 training samples
    summary = run_training(micro_experiment(batch_size=64), tmp_path, train, val, fake_anchors(),
                           progress=False)  # fmt: skip
    assert summary["step"] == 2  # 2 epochs x 1 step
    assert "batch_size = 8" in (tmp_path / "config.toml").read_text()


def test_a_set_smaller_than_the_ranks_is_refused() -> None:
    from flowdrive_pipeline.errors import ConfigError
    from flowdrive_pipeline.train.loop import fit_batch_to_set

    config = micro_experiment(batch_size=4)
    assert fit_batch_to_set(config, 8, world=2) is config
    assert fit_batch_to_set(config, 6, world=2).train.batch_size == 3
    with pytest.raises(ConfigError, match="1 training samples < 2 ranks"):
        fit_batch_to_set(config, 1, world=2)
