"""Preloading a split at the model's input resolution gives the model the same inputs."""

from __future__ import annotations

import torch

from flowdrive_pipeline.model.config import PerceptionConfig
from flowdrive_pipeline.model.perception import prepare_inputs
from flowdrive_pipeline.train.data import collate, preload, spread_subset
from tests.model.fakes import FakeCache


def test_preload_matches_on_the_fly_resize() -> None:
    base = FakeCache(3)
    cfg = PerceptionConfig(camera_hw=(64, 256), lidar_hw=(64, 64))
    memory = preload(base, cfg.camera_hw, cfg.lidar_hw, num_workers=0)
    assert len(memory) == 3 and memory[1]["token"] == "tok0001"
    item = memory[2]
    assert item["camera"].shape == (3, 64, 256) and item["camera"].dtype == torch.uint8
    assert torch.equal(item["bev_semantic"], base[2]["bev_semantic"])
    assert item["bev_semantic"].dtype == torch.int64
    full = collate([base[i] for i in range(3)])
    small = collate([memory[i] for i in range(3)])
    cam_full, lid_full = prepare_inputs(full["camera"], full["lidar_bev"], cfg)
    cam_small, lid_small = prepare_inputs(small["camera"], small["lidar_bev"], cfg)
    assert torch.allclose(lid_full, lid_small)
    # only the rounding to uint8 differs: half a grey level over the ImageNet std
    assert (cam_full - cam_small).abs().max() <= 0.5 / 255 / 0.224 + 1e-5


def test_spread_subset_covers_the_split() -> None:
    picked = spread_subset(FakeCache(10), 3)
    assert [picked[i]["token"] for i in range(3)] == ["tok0000", "tok0004", "tok0009"]
    assert len(spread_subset(FakeCache(4), 0)) == 4
