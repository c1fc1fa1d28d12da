"""Hungarian matching, positive-mode selection, focal and detection losses."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from flowdrive_pipeline.model.losses import (
    detection_loss,
    hungarian_match,
    positive_mode,
    semantic_loss,
    sigmoid_focal_loss,
)


def test_hungarian_match_on_hand_built_cost() -> None:
    cost = np.array([[4.0, 1.0, 3.0], [2.0, 0.0, 5.0], [3.0, 2.0, 2.0]])
    rows, cols = hungarian_match(cost)
    # greedy would take (1, 1) = 0 first; the optimum is 1 + 2 + 2 = 5
    assert dict(zip(rows.tolist(), cols.tolist(), strict=True)) == {0: 1, 1: 0, 2: 2}
    assert cost[rows, cols].sum() == 5.0


def test_detection_loss_is_zero_box_error_for_permuted_exact_predictions() -> None:
    gt = torch.zeros(1, 4, 5)
    gt[0, :2] = torch.tensor([[10.0, 2.0, 0.1, 4.5, 2.0], [-5.0, 8.0, 0.0, 4.0, 1.8]])
    labels = torch.tensor([[True, True, False, False]])
    boxes = torch.zeros(1, 3, 5)
    boxes[0, 0] = torch.tensor([100.0, 100.0, 0.0, 1.0, 1.0])  # far off: unmatched
    boxes[0, 1], boxes[0, 2] = gt[0, 1], gt[0, 0]
    logits = torch.tensor([[-20.0, 20.0, 20.0]])
    cls, box = detection_loss(boxes, logits, gt, labels)
    assert float(box) == 0.0
    assert float(cls) < 1e-6


def test_positive_mode_is_nearest_anchor() -> None:
    anchors = torch.zeros(1, 3, 8, 2)
    anchors[0, 1, :, 0] = 10.0
    anchors[0, 2, :, 0] = 20.0
    gt = torch.full((2, 8, 2), 0.0)
    gt[0, :, 0], gt[1, :, 0] = 12.0, 19.0
    assert positive_mode(anchors, gt).tolist() == [1, 2]


def test_focal_loss_value() -> None:
    loss = sigmoid_focal_loss(torch.zeros(1), torch.ones(1), gamma=2.0, alpha=0.25)
    assert math.isclose(float(loss), 0.25 * 0.5**2 * math.log(2.0), rel_tol=1e-6)


def test_planning_loss_kinds_and_positive_trajectory() -> None:
    import torch.nn.functional as F

    from flowdrive_pipeline.model.losses import planning_loss

    scores = torch.tensor([[2.0, -1.0, 0.5]])
    poses = torch.zeros(1, 3, 8, 3)
    poses[0, 2] = 1.0  # the positive mode is off by 1 in x, y and heading
    gt = torch.zeros(1, 8, 3)
    positive = torch.tensor([2])
    mode, traj = planning_loss(scores, poses, gt, positive, "ce")
    assert torch.isclose(mode, F.cross_entropy(scores, positive))
    assert float(traj) == 1.0  # only the positive mode is regressed
    bce, _ = planning_loss(scores, poses, gt, positive, "bce")
    target = torch.tensor([[0.0, 0.0, 1.0]])
    assert torch.isclose(bce, F.binary_cross_entropy_with_logits(scores, target))


def test_semantic_loss_class_weights_count_a_class_more() -> None:
    """Two pixels, one background predicted well, one vehicle predicted badly: weighting the
    vehicle class 9x moves the mean CE to (1 * l_bg + 9 * l_veh) / 10; no weights is the mean."""
    logits = torch.zeros(1, 7, 1, 2)
    logits[0, 0, 0, :] = 3.0  # both pixels say "background"
    target = torch.tensor([[[0, 5]]])
    per_pixel = torch.nn.functional.cross_entropy(logits, target, reduction="none")[0, 0]
    assert semantic_loss(logits, target).item() == pytest.approx(per_pixel.mean().item())
    weights = [1.0, 1.0, 1.0, 1.0, 1.0, 9.0, 1.0]
    expected = (per_pixel[0] + 9 * per_pixel[1]) / 10
    assert semantic_loss(logits, target, weights).item() == pytest.approx(expected.item())


def test_blended_plan_is_the_blend_predict_drives() -> None:
    """The differentiable blend of the logits equals predict's blend of the written scores
    (sigmoid for bce, softmax for ce), headings by their circular mean across +-pi."""
    from flowdrive_pipeline.model.losses import blended_plan
    from flowdrive_pipeline.predict.selection import blend_candidates

    gen = torch.Generator().manual_seed(0)
    scores = torch.randn(4, 5, generator=gen, dtype=torch.float64) * 3
    poses = torch.randn(4, 5, 8, 3, generator=gen, dtype=torch.float64)
    poses[..., 2] = torch.where(poses[..., 2] > 0, math.pi - 0.1, -math.pi + 0.1)
    for kind, probs in (("bce", scores.sigmoid()), ("ce", scores.softmax(-1))):
        for temperature in (1.0, 2.0):
            plan = blended_plan(scores, poses, kind, temperature).numpy()
            expected = blend_candidates(poses.numpy(), probs.numpy(), temperature)
            np.testing.assert_allclose(plan, expected, atol=1e-9)


def test_driven_plan_loss_pulls_every_weighted_candidate_to_the_gt() -> None:
    """Unlike eq. 10 (only the positive mode), the driven-plan L1 sends a gradient to every
    candidate in proportion to its blend weight, and to the scores."""
    from flowdrive_pipeline.model.losses import blended_plan, pose_l1

    scores = torch.tensor([[2.0, 0.0, -30.0]], requires_grad=True)
    poses = torch.zeros(1, 3, 8, 3)
    poses[0, 1, :, 0] = 2.0  # mode 1 is 2 m ahead of the GT at every waypoint
    poses.requires_grad_(True)
    loss = pose_l1(blended_plan(scores, poses, "bce", 2.0), torch.zeros(1, 8, 3))
    loss.backward()
    weights = torch.softmax(torch.nn.functional.logsigmoid(scores.detach()) / 2.0, -1)[0]
    assert torch.isclose(loss, 2.0 * weights[1] / 3)  # mean over x, y, heading
    grad_x = poses.grad[0, :, 0, 0]
    assert grad_x[0] > 0 and grad_x[1] > 0 and grad_x[2].abs() < 1e-6
    assert scores.grad[0, 1] > 0  # lowering the offset mode's score lowers the loss


def test_jerk_l1_is_zero_for_constant_acceleration_and_exact_for_a_cubic() -> None:
    """x = a t^2 + v t from the origin has no third difference; x = c t^3 has 6 c dt^3 at every
    step, so over (x, y) with y = 0 the mean is 3 c dt^3. Every candidate gets a gradient."""
    from flowdrive_pipeline.model.losses import jerk_l1

    t = torch.arange(1, 9) * 0.5
    poses = torch.zeros(2, 8, 3)
    poses[0, :, 0] = 0.8 * t**2 + 10.0 * t
    poses[1, :, 0] = 0.4 * t**3
    assert jerk_l1(poses[:1]).abs() < 1e-5
    assert torch.isclose(jerk_l1(poses[1:]), torch.tensor(3 * 0.4 * 0.5**3))
    candidates = poses[1:].repeat(3, 1, 1).unsqueeze(0).requires_grad_(True)  # (1, 3, 8, 3)
    jerk_l1(candidates).backward()
    assert (candidates.grad[0, :, :, 0].abs().sum(-1) > 0).all()
