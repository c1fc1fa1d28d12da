"""FlowDrive (Fig. 3): perception -> flow fields -> anchor refinement -> diffusion planner.

Every model here has the same three methods:
  forward(batch) -> outputs          (training pass, with noise drawn from torch's global RNG)
  compute_loss(outputs, batch) -> {name: weighted loss tensor, ..., "total": sum}
  predict(batch, noise) -> {"poses": (B, K, 8, 3), "scores": (B, K) in [0, 1], ...}

Inference is deterministic and per scene: the DDIM start noise is one (K, 8, 2) tensor
(`start_noise(K, seed)`) shared by every scene of every batch, so a scene's plan depends on the
scene and the seed only, never on its batch or its position in the split; adjacent frames, which
EC compares, start from the same noise.

Ablation switches (Table 2): `flow.enabled` (no FlowFieldHead, no "flow" loss), `planner.
adaptive_anchors` (no AnchorRefiner, refined anchors = the K-Means anchors, no "anchor" loss),
`planner.motion_decoupling` (no gating, one shared head feature). All off = DiffusionDrive.
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from flowdrive_pipeline.model.anchor_refine import AnchorRefiner
from flowdrive_pipeline.model.config import ModelConfig
from flowdrive_pipeline.model.diffusion import (
    DiffusionSchedule,
    denormalise_xy,
    inference_timesteps,
    normalise_xy,
    start_noise,
)
from flowdrive_pipeline.model.flow import FlowFieldHead
from flowdrive_pipeline.model.gt_perception import GroundTruthPerception
from flowdrive_pipeline.model.losses import (
    blended_plan,
    detection_loss,
    jerk_l1,
    planning_loss,
    pose_l1,
    positive_mode,
    semantic_loss,
)
from flowdrive_pipeline.model.perception import Perception
from flowdrive_pipeline.model.planner import DiffusionPlanner


def perception_losses(cfg: ModelConfig, out: dict[str, Any], batch: dict[str, Tensor]) -> dict:
    """L_aux (eq. 13): BEV semantic CE + agent detection (Hungarian BCE + box L1, the box with
    its velocity when `perception.agent_velocity`). None for ground-truth perception."""
    if cfg.perception.source == "ground_truth":
        return {}
    w = cfg.loss
    gt_boxes = batch["agent_states"]  # (B, 30, 5)
    if cfg.perception.agent_velocity:
        gt_boxes = torch.cat([gt_boxes, batch["agent_velocity"]], dim=-1)  # (B, 30, 7)
    det_cls, det_box = detection_loss(
        out["agent_boxes"], out["agent_logits"], gt_boxes, batch["agent_labels"]
    )
    losses = {
        "seg": w.seg * semantic_loss(out["bev_semantic_logits"], batch["bev_semantic"],
                                     w.seg_class_weights),  # fmt: skip
        "det_cls": w.det_cls * det_cls,
        "det_box": w.det_box * det_box,
    }
    if "pedestrian_logits" in out:  # the same Hungarian loss on the pedestrian queries
        gt_peds = batch["pedestrian_states"]
        if cfg.perception.agent_velocity:
            gt_peds = torch.cat([gt_peds, batch["pedestrian_velocity"]], dim=-1)
        ped_cls, ped_box = detection_loss(
            out["pedestrian_boxes"], out["pedestrian_logits"], gt_peds, batch["pedestrian_labels"]
        )
        losses["ped_cls"] = w.det_cls * ped_cls
        losses["ped_box"] = w.det_box * ped_box
    return losses


class FlowDriveModel(nn.Module):
    def __init__(self, cfg: ModelConfig, anchors: Tensor) -> None:
        super().__init__()
        self.cfg = cfg
        p, pl = cfg.perception, cfg.planner
        d = p.d_model
        self.perception = Perception(p) if p.source == "sensors" else GroundTruthPerception(p)
        self.bev_proj = nn.Conv2d(p.bev_channels, d, 1)  # F_BEV at query width
        self.register_buffer("anchors", anchors.float().clone())  # A (K, 8, 2) m, in checkpoints
        self.flow = FlowFieldHead(d, p.num_heads, p.ffn_dim, cfg.flow) if cfg.flow.enabled else None
        self.refiner = (
            AnchorRefiner(
                d, p.num_heads, p.ffn_dim, pl.num_anchors, pl.refine_layers, pl.offset_radius
            )
            if pl.adaptive_anchors
            else None
        )
        self.planner = DiffusionPlanner(
            d,
            p.num_heads,
            p.ffn_dim,
            pl.num_anchors,
            pl.decoder_layers,
            pl.motion_decoupling,
            pl.heading,
        )
        self.schedule = DiffusionSchedule(pl.num_train_timesteps)

    def encode(self, batch: dict[str, Tensor]) -> dict[str, Any]:
        """Perception, flow fields (eq. 4), refined anchors (eq. 5), the planner's context."""
        scene: dict[str, Any] = self.perception(batch)
        scene["bev_features"] = self.bev_proj(scene["bev_map"])  # (B, D, H, W)
        scene["status"] = batch["status"]  # (B, 8)
        scene_tokens = scene["bev_tokens"]
        context = [scene["agent_queries"], scene["ego_query"]]  # (B, A, D), (B, 1, D)
        if self.flow is not None:
            scene["flow_tokens"], scene["fields"] = self.flow(scene["bev_features"])
            scene_tokens = scene["flow_tokens"]
            if self.cfg.flow.condition_planner:  # F_flow conditions the planner (Fig. 3)
                context.append(scene["flow_tokens"])  # (B, N, D)
        scene["planner_context"] = torch.cat(context, dim=1)  # (B, A+1[+N], D)
        B = scene_tokens.shape[0]
        if self.refiner is None:
            scene["refined_anchors"] = self.anchors.expand(B, -1, -1, -1)  # (B, K, 8, 2)
        else:
            scene["refined_anchors"] = self.refiner(self.anchors, batch["status"], scene_tokens)
        return scene

    def _base(self, scene: dict[str, Any]) -> Tensor | None:
        """The first decoder layer's residual base: the refined anchors, or None (noisy points)."""
        return scene["refined_anchors"] if self.cfg.planner.residual_base == "anchor" else None

    def positive(self, out: dict[str, Any], gt: Tensor) -> Tensor:
        """y_k of eq. 10 and eq. 11 (B,), one for both (`planner.positive`), from detached
        tensors: the last layer's prediction, the K-Means anchor or the refined anchor nearest
        the GT."""
        kind = self.cfg.planner.positive
        if kind == "prediction":
            reference = out["layers"][-1][1][..., :2]  # (B, K, 8, 2)
        elif kind == "kmeans":
            reference = self.anchors.unsqueeze(0)  # (1, K, 8, 2)
        else:
            reference = out["refined_anchors"]
        return positive_mode(reference.detach(), gt[..., :2])

    def forward(self, batch: dict[str, Tensor]) -> dict[str, Any]:
        scene = self.encode(batch)
        a0 = normalise_xy(scene["refined_anchors"])  # (B, K, 8, 2) in [-1, 1]
        B = a0.shape[0]
        t = torch.randint(0, self.cfg.planner.train_t_max, (B,), device=a0.device)  # truncated
        noisy = self.schedule.add_noise(a0, torch.randn_like(a0), t).clamp(-1.0, 1.0)  # eq. 6
        scene["layers"] = self.planner(denormalise_xy(noisy), t, scene, self._base(scene))
        return scene

    def compute_loss(self, out: dict[str, Any], batch: dict[str, Tensor]) -> dict[str, Tensor]:
        w, pl = self.cfg.loss, self.cfg.planner
        gt = batch["trajectory"]  # (B, 8, 3)
        refined = out["refined_anchors"]
        positive = self.positive(out, gt)  # y_k of eq. 10 and 11 (B,)
        focal = (pl.focal_gamma, pl.focal_alpha)
        heading_loss = pl.heading == "head"
        per_layer = [  # eq. 10 on every decoder layer: (mode, traj)
            planning_loss(scores, poses, gt, positive, pl.mode_loss, focal, heading_loss)
            for scores, poses in out["layers"]
        ]
        losses: dict[str, Tensor] = {
            "mode": w.mode * torch.stack([m for m, _ in per_layer]).sum(),
            "traj": w.traj * torch.stack([t for _, t in per_layer]).sum(),
        }
        if w.driven > 0:  # the plan the blend selection drives, from the last layer
            scores, poses = out["layers"][-1]
            plan = blended_plan(scores, poses, pl.mode_loss, pl.selection_temperature)
            losses["driven"] = w.driven * pose_l1(plan, gt, heading_loss)  # as eq. 10's L1
        if w.smooth > 0:  # every candidate of the last layer, not only the positive one
            losses["smooth"] = w.smooth * jerk_l1(out["layers"][-1][1])
        if self.refiner is not None:  # eq. 11: L1 of the positive refined anchor
            chosen = refined[torch.arange(gt.shape[0]), positive]  # (B, 8, 2)
            losses["anchor"] = w.anchor * F.l1_loss(chosen, gt[..., :2])
            offsets = refined - self.anchors.unsqueeze(0)  # (B, K, 8, 2) m, all K modes
            losses["anchor_offset"] = w.anchor_offset * offsets.abs().mean()
        if self.flow is not None:  # eq. 12: MSE of both fields
            target = self.flow.standardise(batch["u_risk"], batch["u_lane"])
            losses["flow"] = (
                w.flow
                * F.mse_loss(out["fields"], target, reduction="none").mean(dim=(0, 2, 3)).sum()
            )
        losses.update(perception_losses(self.cfg, out, batch))
        losses["total"] = torch.stack(list(losses.values())).sum()
        return losses

    @torch.no_grad()
    def predict(self, batch: dict[str, Tensor], noise: Tensor | None = None) -> dict:
        """Truncated DDIM: noise the refined anchors to t_start, denoise t_start -> ... -> 0.

        noise: the start noise, (K, 8, 2) shared by every scene (default `start_noise(K, 0)`)
        or (B, K, 8, 2). Later steps add the offsets to the refined anchor (default) or to the
        previous x0 (`planner.later_step_base = "previous"`)."""
        pl = self.cfg.planner
        scene = self.encode(batch)
        z = normalise_xy(scene["refined_anchors"])  # (B, K, 8, 2)
        if noise is None:
            noise = start_noise(z.shape[1], 0)
        noise = noise.to(z).expand_as(z)
        B = z.shape[0]
        x_t = self.schedule.add_noise(
            z, noise, torch.full((B,), pl.infer_t_start, device=z.device)
        ).clamp(-1.0, 1.0)
        base = self._base(scene)
        for t, t_prev in inference_timesteps(pl.infer_t_start, pl.infer_steps):
            t_batch = torch.full((B,), t, device=z.device)
            scores, poses = self.planner(denormalise_xy(x_t), t_batch, scene, base)[-1]
            x0 = normalise_xy(poses[..., :2]).clamp(-1.0, 1.0)
            x_t = self.schedule.ddim_step(x_t, x0, t, t_prev)  # eq. 7
            if base is not None and pl.later_step_base == "previous":
                base = denormalise_xy(x0)
        probs = scores.softmax(-1) if pl.mode_loss == "ce" else scores.sigmoid()  # (B, K)
        result = {"poses": poses, "scores": probs, "anchors": scene["refined_anchors"]}
        if self.flow is not None:
            result["fields"] = self.flow.destandardise(scene["fields"])  # (B, 2, Hf, Wf)
        return result
