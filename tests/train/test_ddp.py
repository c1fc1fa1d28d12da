"""DDP with 2 gloo processes on CPU: ranks stay in sync, only rank 0 writes."""

from __future__ import annotations

import os
import socket
from pathlib import Path

import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from flowdrive_pipeline.train.config import ExperimentConfig, TrainConfig
from flowdrive_pipeline.train.loop import run_training
from tests.model.fakes import FakeCache, fake_anchors, micro_config


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _worker(rank: int, world: int, port: int, out: str) -> None:
    os.environ.update(
        {
            "MASTER_ADDR": "127.0.0.1",
            "MASTER_PORT": str(port),
            "RANK": str(rank),
            "LOCAL_RANK": str(rank),
            "WORLD_SIZE": str(world),
        }
    )
    torch.set_num_threads(1)
    config = ExperimentConfig(
        name="ddp",
        model=micro_config(),
        train=TrainConfig(epochs=1, batch_size=2, warmup_steps=1, log_every=1, max_val_samples=2),
    )
    summary = run_training(
        config, Path(out) / "run", FakeCache(8), FakeCache(2), fake_anchors(), progress=False
    )
    torch.save(
        {"step": summary["step"], "model": summary["model"].state_dict()},
        Path(out) / f"rank{rank}.pt",
    )
    dist.destroy_process_group()


def test_ddp_two_gloo_ranks(tmp_path: Path) -> None:
    mp.spawn(_worker, args=(2, _free_port(), str(tmp_path)), nprocs=2, join=True)
    r0 = torch.load(tmp_path / "rank0.pt", weights_only=True)
    r1 = torch.load(tmp_path / "rank1.pt", weights_only=True)
    assert r0["step"] == r1["step"] == 2  # 8 samples / (2 per rank x 2 ranks)
    for key, value in r0["model"].items():
        if "running_" in key or "num_batches" in key:  # BatchNorm statistics stay per rank
            continue
        assert torch.equal(value, r1["model"][key]), key
    rows = (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()
    assert len([r for r in rows if '"epoch"' in r]) == 1  # written once, by rank 0
    assert (tmp_path / "run" / "checkpoints" / "last.pt").exists()
