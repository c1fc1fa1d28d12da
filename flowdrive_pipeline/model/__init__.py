"""FlowDrive and baseline planners (torch), built from a `ModelConfig`.

model = build_model(cfg, anchors)          # anchors (K, 8, 2) float32, metres
out = model(batch); losses = model.compute_loss(out, batch)
pred = model.predict(batch)                # poses (B, K, 8, 3), scores (B, K)
"""

from __future__ import annotations

import torch
from torch import nn

from flowdrive_pipeline.model.baselines import EgoStatusMLP, TransFuserPlanner
from flowdrive_pipeline.model.config import ModelConfig
from flowdrive_pipeline.model.flowdrive import FlowDriveModel


def build_model(cfg: ModelConfig, anchors: torch.Tensor | None = None) -> nn.Module:
    """The planner named by `cfg.kind`; FlowDrive needs the K-Means anchors (K, 8, 2)."""
    cfg.validate()
    if cfg.kind == "ego-mlp":
        return EgoStatusMLP(cfg)
    if cfg.kind == "transfuser":
        return TransFuserPlanner(cfg)
    if anchors is None:
        raise ValueError("FlowDrive needs anchors (K, 8, 2)")
    return FlowDriveModel(cfg, torch.as_tensor(anchors))


def needs_anchors(cfg: ModelConfig) -> bool:
    return cfg.kind == "flowdrive"


def needs_fields(cfg: ModelConfig) -> bool:
    return cfg.kind == "flowdrive" and cfg.flow.enabled


__all__ = ["ModelConfig", "build_model", "needs_anchors", "needs_fields"]
