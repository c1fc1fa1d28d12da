"""Baselines in the same framework (FlowDrive Table 1): TransFuser and the ego-status MLP.

TransFuser (navsim transfuser_model.py): the same perception, one trajectory query -> MLP ->
8 poses (heading = tanh * pi), single mode. Ego-status MLP (navsim ego_status_mlp_agent.py):
status (8) -> 8 poses, no sensors. Both return K = 1 mode with score 1.
"""

from __future__ import annotations

import math
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from flowdrive_pipeline.model.config import NUM_POSES, STATUS_DIM, ModelConfig
from flowdrive_pipeline.model.flowdrive import perception_losses
from flowdrive_pipeline.model.perception import Perception


def poses_from_raw(raw: Tensor) -> Tensor:
    """(B, 24) -> (B, 1, 8, 3) with heading squashed to (-pi, pi) (navsim TrajectoryHead)."""
    raw = raw.view(-1, 1, NUM_POSES, 3)
    return torch.cat([raw[..., :2], raw[..., 2:].tanh() * math.pi], dim=-1)


class TransFuserPlanner(nn.Module):
    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        d = cfg.perception.d_model
        self.perception = Perception(cfg.perception)
        self.trajectory_head = nn.Sequential(
            nn.Linear(d, cfg.perception.ffn_dim), nn.ReLU(), nn.Linear(cfg.perception.ffn_dim, 24)
        )

    def forward(self, batch: dict[str, Tensor]) -> dict[str, Any]:
        out: dict[str, Any] = self.perception(batch)
        out["poses"] = poses_from_raw(self.trajectory_head(out["ego_query"][:, 0]))
        return out

    def compute_loss(self, out: dict[str, Any], batch: dict[str, Tensor]) -> dict[str, Tensor]:
        losses = {"traj": self.cfg.loss.traj * F.l1_loss(out["poses"][:, 0], batch["trajectory"])}
        losses.update(perception_losses(self.cfg, out, batch))
        losses["total"] = torch.stack(list(losses.values())).sum()
        return losses

    @torch.no_grad()
    def predict(self, batch: dict[str, Tensor], noise: Tensor | None = None) -> dict:
        poses = self.forward(batch)["poses"]
        return {"poses": poses, "scores": torch.ones(poses.shape[:2], device=poses.device)}


class EgoStatusMLP(nn.Module):
    def __init__(self, cfg: ModelConfig, hidden: int = 512) -> None:
        super().__init__()
        self.cfg = cfg
        self.mlp = nn.Sequential(
            nn.Linear(STATUS_DIM, hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
            nn.Linear(hidden, NUM_POSES * 3),
        )

    def forward(self, batch: dict[str, Tensor]) -> dict[str, Any]:
        return {"poses": poses_from_raw(self.mlp(batch["status"]))}

    def compute_loss(self, out: dict[str, Any], batch: dict[str, Tensor]) -> dict[str, Tensor]:
        traj = self.cfg.loss.traj * F.l1_loss(out["poses"][:, 0], batch["trajectory"])
        return {"traj": traj, "total": traj}

    @torch.no_grad()
    def predict(self, batch: dict[str, Tensor], noise: Tensor | None = None) -> dict:
        poses = self.forward(batch)["poses"]
        return {"poses": poses, "scores": torch.ones(poses.shape[:2], device=poses.device)}
