"""FlowDrive and baseline planners (torch), built from a `ModelConfig` whose `kind` names a
learned planner of the registry (flowdrive_pipeline/planners.py).

model = build_model(cfg, anchors)          # anchors (K, 8, 2) float32, metres
out = model(batch); losses = model.compute_loss(out, batch)
pred = model.predict(batch)                # poses (B, K, 8, 3), scores (B, K)
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from flowdrive_pipeline.model.config import ModelConfig
from flowdrive_pipeline.planners import build_planner, planner_entry

if TYPE_CHECKING:  # torch is imported by build_model: the config side (`flowdrive status`,
    import torch  # train/config.py) stays torch-free
    from torch import nn


def build_model(cfg: ModelConfig, anchors: torch.Tensor | None = None) -> nn.Module:
    """The learned planner named by `cfg.kind`; FlowDrive needs the K-Means anchors (K, 8, 2)."""
    import torch

    cfg.validate()
    if not needs_anchors(cfg):
        model = build_planner(cfg.kind, cfg)
    elif anchors is None:
        raise ValueError(f"{cfg.kind} needs anchors (K, 8, 2)")
    else:
        model = build_planner(cfg.kind, cfg, torch.as_tensor(anchors))
    # conv weights in channels-last (NHWC) layout, as `prepare_inputs` gives the sensors: oneDNN's
    # NHWC convolutions are the faster ones on CPU (docs/benchmarks.md); the same numbers up to
    # float rounding, and checkpoints load into either layout
    return model.to(memory_format=torch.channels_last)  # type: ignore[union-attr,return-value]


def needs_anchors(cfg: ModelConfig) -> bool:
    return planner_entry(cfg.kind).needs_anchors


def needs_fields(cfg: ModelConfig) -> bool:
    return planner_entry(cfg.kind).uses_fields and cfg.flow.enabled


__all__ = ["ModelConfig", "build_model", "needs_anchors", "needs_fields"]
