"""Loss terms of FlowDrive eq. 9-13 and the TransFuser auxiliary losses.

L = L_plan + L_anchor + L_flow + L_aux. The positive mode is the anchor nearest the GT (mean L2
over the 8 waypoints, DiffusionDrive LossComputer); L_plan is applied to every decoder layer.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
import torch.nn.functional as F
from scipy.optimize import linear_sum_assignment
from torch import Tensor


def hungarian_match(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-cost assignment of predictions (rows) to targets (columns) (scipy)."""
    rows, cols = linear_sum_assignment(cost)
    return rows, cols


def positive_mode(anchors: Tensor, gt_xy: Tensor) -> Tensor:
    """Index (B,) of the anchor nearest the GT: anchors (B|1, K, 8, 2), gt_xy (B, 8, 2)."""
    dist = (anchors - gt_xy.unsqueeze(1)).norm(dim=-1).mean(dim=-1)  # (B, K)
    return dist.argmin(dim=1)


def sigmoid_focal_loss(logits: Tensor, target: Tensor, gamma: float, alpha: float) -> Tensor:
    """Mean sigmoid focal loss (Lin et al. 2017), as DiffusionDrive's mode classification."""
    p = logits.sigmoid()
    ce = F.binary_cross_entropy_with_logits(logits, target, reduction="none")
    p_t = p * target + (1 - p) * (1 - target)
    alpha_t = alpha * target + (1 - alpha) * (1 - target)
    return (alpha_t * (1 - p_t) ** gamma * ce).mean()


def planning_loss(
    scores: Tensor,
    poses: Tensor,
    gt: Tensor,
    positive: Tensor,
    kind: str = "bce",
    focal: tuple[float, float] = (2.0, 0.25),
    heading: bool = True,
) -> tuple[Tensor, Tensor]:
    """Eq. 10 per layer: (mode loss, trajectory L1 of the positive mode).

    scores (B, K) logits, poses (B, K, 8, 3), gt (B, 8, 3), positive (B,). The mode loss `kind`:
    "bce" on y_k (eq. 10), "focal" (DiffusionDrive, focal = (gamma, alpha)) or "ce" (softmax
    cross-entropy over the K modes). The trajectory L1 is over x, y and the wrapped heading
    difference (`heading`), or over x, y alone (heading derived from xy, not learnt).
    """
    target = F.one_hot(positive, scores.shape[1]).to(scores)  # y_k (B, K)
    if kind == "ce":
        mode = F.cross_entropy(scores, positive)
    elif kind == "focal":
        mode = sigmoid_focal_loss(scores, target, *focal)
    else:
        mode = F.binary_cross_entropy_with_logits(scores, target)
    chosen = poses[torch.arange(poses.shape[0]), positive]  # (B, 8, 3)
    return mode, pose_l1(chosen, gt, heading)


def pose_l1(plan: Tensor, gt: Tensor, heading: bool = True) -> Tensor:
    """Mean L1 of poses (B, 8, 3) to the GT (B, 8, 3) over x, y and the wrapped heading
    difference (`heading`), or over x, y alone (heading derived from xy, not learnt)."""
    errors = (plan[..., :2] - gt[..., :2]).abs()  # (B, 8, 2)
    if heading:
        dh = wrap_angle(plan[..., 2] - gt[..., 2]).abs()  # (B, 8): pi and -pi coincide
        errors = torch.cat([errors, dh.unsqueeze(-1)], dim=-1)  # (B, 8, 3)
    return errors.mean()


def jerk_l1(poses: Tensor) -> Tensor:
    """Mean |third difference| (m) of the xy of trajectories (..., 8, 3) at 0.5 s, the ego's
    origin prepended: jerk x 0.125 s^3. Zero for every constant-acceleration path; EC fails most
    on the jerk term (the RMS of two frames' jerk difference, benchmarks/plan_consistency.py)."""
    xy = poses[..., :2]
    path = torch.cat([torch.zeros_like(xy[..., :1, :]), xy], dim=-2)  # (..., 9, 2)
    return torch.diff(path, n=3, dim=-2).abs().mean()  # over (..., 6, 2)


def blended_plan(scores: Tensor, poses: Tensor, mode_loss: str, temperature: float) -> Tensor:
    """The plan `planner.selection = "blend"` drives, differentiable: (B, K) logits, (B, K, 8, 3)
    poses -> (B, 8, 3), the candidates' mean weighted by p^(1/T) with p the scores predict
    writes (sigmoid, or softmax for "ce"), headings by their circular mean.

    p^(1/T) / sum p^(1/T) = softmax(log p / T), computed from the log-probabilities so that a
    confident mode's weight does not underflow; predict.selection.blend_candidates is the same
    rule on the written scores."""
    log_p = F.log_softmax(scores, -1) if mode_loss == "ce" else F.logsigmoid(scores)  # (B, K)
    w = torch.softmax(log_p / temperature, dim=-1)[..., None]  # (B, K, 1)
    xy = (w[..., None] * poses[..., :2]).sum(dim=1)  # (B, 8, 2)
    heading = torch.atan2((w * poses[..., 2].sin()).sum(dim=1),
                          (w * poses[..., 2].cos()).sum(dim=1))  # fmt: skip  # (B, 8)
    return torch.cat([xy, heading.unsqueeze(-1)], dim=-1)


def wrap_angle(angle: Tensor) -> Tensor:
    """Angles to (-pi, pi]."""
    return torch.atan2(angle.sin(), angle.cos())


def detection_loss(
    boxes: Tensor, logits: Tensor, gt_boxes: Tensor, gt_labels: Tensor
) -> tuple[Tensor, Tensor]:
    """TransFuser agent loss: Hungarian match on BCE + xy L1, then BCE (all) + box L1 (matched).

    boxes (B, A, C), logits (B, A), gt_boxes (B, G, C), gt_labels (B, G) bool; C = 5
    (x, y, heading, length, width) or 7 (with vx, vy).
    """
    B, A = logits.shape
    target_cls = torch.zeros_like(logits)
    matched_pred, matched_gt = [], []
    with torch.no_grad():
        for b in range(B):
            valid = torch.nonzero(gt_labels[b]).squeeze(1)  # (G_b,)
            if valid.numel() == 0:
                continue
            # cost: classification (-log p) + L1 of the centres (navsim transfuser_loss.py)
            cls_cost = F.softplus(-logits[b])[:, None]  # (A, 1)
            xy_cost = torch.cdist(boxes[b, :, :2], gt_boxes[b, valid, :2], p=1)  # (A, G_b)
            rows, cols = hungarian_match((cls_cost + xy_cost).float().cpu().numpy())
            matched_pred.append(b * A + torch.as_tensor(rows, device=logits.device))
            cols_t = torch.as_tensor(cols, device=logits.device)
            matched_gt.append(b * gt_boxes.shape[1] + valid[cols_t])
    target_cls = target_cls.view(-1)
    if matched_pred:
        target_cls[torch.cat(matched_pred)] = 1.0
    cls = F.binary_cross_entropy_with_logits(logits, target_cls.view(B, A))
    if not matched_pred:
        return cls, boxes.sum() * 0.0
    pred = boxes.reshape(B * A, boxes.shape[-1])[torch.cat(matched_pred)]
    gt = gt_boxes.reshape(-1, gt_boxes.shape[-1])[torch.cat(matched_gt)]
    return cls, F.l1_loss(pred, gt)


def semantic_loss(logits: Tensor, target: Tensor, class_weights: Sequence[float] = ()
                  ) -> Tensor:  # fmt: skip
    """Pixel-wise CE of the BEV semantic map: logits (B, 7, 128, 256), target (B, 128, 256);
    `class_weights` (7,) as torch's weighted CE (the mean divides by the summed weights)."""
    weight = logits.new_tensor(class_weights) if class_weights else None
    return F.cross_entropy(logits, target.long(), weight=weight)
