"""Tiny in-memory stand-ins for the cache: a batch / dataset with the CacheDataset keys."""

from __future__ import annotations

from typing import Any

import torch
from torch.utils.data import Dataset

FIELD_HW = (16, 16)


def fake_sample(seed: int, field_hw: tuple[int, int] = FIELD_HW) -> dict[str, Any]:
    """One sample shaped like a `CacheDataset` item (with fields); its future follows its speed."""
    g = torch.Generator().manual_seed(seed)
    speed = float(torch.rand(1, generator=g)) * 10.0
    command = torch.zeros(4)
    command[seed % 4] = 1.0
    t = torch.arange(1, 9, dtype=torch.float32) * 0.5
    trajectory = torch.stack([speed * t, 0.1 * speed * t * (seed % 3 - 1), torch.zeros(8)], -1)
    labels = torch.zeros(30, dtype=torch.bool)
    labels[: seed % 4] = True
    states = torch.rand(30, 5, generator=g) * torch.tensor([20.0, 20.0, 1.0, 5.0, 2.0])
    return {
        "token": f"tok{seed:04d}",
        "camera": torch.randint(0, 256, (3, 256, 1024), generator=g, dtype=torch.uint8),
        "lidar_bev": torch.rand(1, 256, 256, generator=g),
        "status": torch.cat([command, torch.tensor([speed, 0.0, 0.1, 0.0])]),
        "trajectory": trajectory,
        "agent_states": states * labels[:, None],
        "agent_labels": labels,
        "bev_semantic": torch.randint(0, 7, (128, 256), generator=g),
        "u_risk": torch.rand(field_hw, generator=g),
        "u_lane": torch.rand(field_hw, generator=g) * 100.0,
    }


class FakeCache(Dataset):
    """`n` deterministic fake samples."""

    def __init__(self, n: int, field_hw: tuple[int, int] = FIELD_HW) -> None:
        self.samples = [fake_sample(i, field_hw) for i in range(n)]

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, index: int) -> dict[str, Any]:
        return self.samples[index]


def fake_batch(batch_size: int = 2, field_hw: tuple[int, int] = FIELD_HW) -> dict[str, Any]:
    from flowdrive_pipeline.train.data import collate

    return collate([fake_sample(i, field_hw) for i in range(batch_size)])


def fake_anchors(k: int = 20) -> torch.Tensor:
    """(K, 8, 2): straight lines at K speeds, fanned laterally."""
    t = torch.arange(1, 9, dtype=torch.float32) * 0.5
    speeds = torch.linspace(0.0, 12.0, k)
    lateral = torch.linspace(-0.2, 0.2, k)
    return torch.stack([speeds[:, None] * t, lateral[:, None] * speeds[:, None] * t], -1)


def micro_config(kind: str = "flowdrive", **planner: Any):
    """A very small ModelConfig for fast tests (fields on the FIELD_HW grid)."""
    from flowdrive_pipeline.model.config import (
        FlowConfig,
        ModelConfig,
        PerceptionConfig,
        PlannerConfig,
    )

    perception = PerceptionConfig(
        widths=(8, 16, 16, 32), d_model=32, num_heads=4, ffn_dim=64, bev_channels=16, gpt_heads=4
    )
    flow = FlowConfig(
        enabled=planner.pop("flow", True),
        condition_planner=planner.pop("condition_planner", True),
        query_hw=(4, 4),
        field_hw=FIELD_HW,
    )
    return ModelConfig(
        kind=kind, perception=perception, flow=flow, planner=PlannerConfig(**planner)
    )
