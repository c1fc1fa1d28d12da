"""Perception, measured: agent detection precision / recall, BEV semantic IoU, flow-field error.

Every metric is a ratio of sums, so it is accumulated as per-scene counts (true / false
positives and misses, intersection and union cells, absolute-error sums and cell counts) that
add up exactly over batches, epochs and splits, and that a bootstrap over scenes can resample.

- Detection (per class: vehicles from `agent_boxes` / `agent_logits` against `agent_states` /
  `agent_labels`, pedestrians from the pedestrian head against `pedestrian_states` /
  `pedestrian_labels`): a prediction counts when its existence probability is >= 0.5; only
  predicted and ground-truth agents within the 32 m range count (|x|, |y| <= 32 m, the square
  navsim's agent targets keep: cache/targets.py `agent_targets`); predictions and ground truth are
  matched one to one (Hungarian, most matches first, then the least total distance) and a pair
  is a true positive when their centres are <= 2 m apart. Precision = TP / (TP + FP), recall =
  TP / (TP + FN); undefined (NaN) when nothing was predicted / nothing was there.
- BEV semantics: the argmax class per cell against `bev_semantic`; IoU per class = intersection
  / union summed over scenes; mIoU the mean over the classes present (union > 0).
- Flow fields (FlowDrive): mean absolute error of the destandardised predicted U_risk, U_lane
  against their targets (`u_risk`, `u_lane`), in field units, over every finite target cell.

Names follow DESIGN.md: det_precision_<cls>, det_recall_<cls>, bev_iou_<class>, bev_miou,
field_mae_risk, field_mae_lane.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from torch import Tensor

# cache/targets.py BACKGROUND, ROAD, ... PEDESTRIAN = range(7) (navsim bev_semantic_classes);
# the model layer does not import the cache, tests/model pins that the two agree
BEV_CLASSES = ("background", "road", "walkway", "centerline", "static_object", "vehicle",
               "pedestrian")  # fmt: skip
DETECTION_CLASSES = ("vehicle", "pedestrian")
FIELDS = ("risk", "lane")
EXISTENCE_THRESHOLD = 0.5  # a predicted agent exists when sigmoid(logit) >= 0.5
MATCH_RADIUS_M = 2.0  # centre distance of a true positive
RANGE_M = 32.0  # agents counted: |x|, |y| <= 32 m (navsim agent targets' range)
_UNMATCHABLE = 1e6  # cost of a pair further apart than MATCH_RADIUS_M

# (prediction boxes, prediction logits, ground-truth states, ground-truth labels) per class
_DETECTION_KEYS = {
    "vehicle": ("agent_boxes", "agent_logits", "agent_states", "agent_labels"),
    "pedestrian": ("pedestrian_boxes", "pedestrian_logits", "pedestrian_states",
                   "pedestrian_labels"),  # fmt: skip
}


def matched_pairs(pred_xy: np.ndarray, gt_xy: np.ndarray, radius: float = MATCH_RADIUS_M) -> int:
    """How many of (P, 2) predicted and (G, 2) ground-truth centres pair up one to one within
    `radius` m: the Hungarian assignment with pairs beyond the radius priced out, so it finds
    the most such pairs (then the least total distance)."""
    if not len(pred_xy) or not len(gt_xy):
        return 0
    distance = np.linalg.norm(pred_xy[:, None] - gt_xy[None], axis=-1)  # (P, G)
    cost = np.where(distance <= radius, distance, _UNMATCHABLE)
    rows, cols = linear_sum_assignment(cost)
    return int((distance[rows, cols] <= radius).sum())


def _in_range(xy: np.ndarray) -> np.ndarray:
    return (np.abs(xy) <= RANGE_M).all(axis=-1)


def detection_counts(boxes: Tensor, logits: Tensor, gt_states: Tensor, gt_labels: Tensor
                     ) -> np.ndarray:  # fmt: skip
    """(B, 3) true positives, false positives and misses per scene.

    boxes (B, A, 5|7) and logits (B, A) predicted; gt_states (B, G, 5|7), gt_labels (B, G)."""
    pred_xy = boxes[..., :2].detach().float().cpu().numpy()  # (B, A, 2)
    fires = (torch.sigmoid(logits.detach().float()) >= EXISTENCE_THRESHOLD).cpu().numpy()
    gt_xy = gt_states[..., :2].detach().float().cpu().numpy()  # (B, G, 2)
    present = gt_labels.detach().bool().cpu().numpy()
    out = np.zeros((len(pred_xy), 3), np.int64)
    for i in range(len(pred_xy)):
        pred = pred_xy[i][fires[i] & _in_range(pred_xy[i])]
        gt = gt_xy[i][present[i] & _in_range(gt_xy[i])]
        tp = matched_pairs(pred, gt)
        out[i] = (tp, len(pred) - tp, len(gt) - tp)
    return out


def semantic_classes(logits: Tensor) -> Tensor:
    """argmax over the classes of (B, C, H, W) logits -> (B, H, W). `max(dim=1).indices`, not
    `argmax(dim=1)`: the same indices (both the first maximum), but torch's CPU argmax over a
    non-last dimension is ~6x slower (74 against 13 ms for a batch of 16 semantic maps)."""
    return logits.max(dim=1).indices


def semantic_counts(logits: Tensor, target: Tensor) -> tuple[np.ndarray, np.ndarray]:
    """(B, C) intersection and union cell counts per class of argmax(logits) (B, C, H, W)
    against the target classes (B, H, W), from one per-scene confusion matrix."""
    B, C = logits.shape[:2]
    pred = semantic_classes(logits.detach()).flatten(1)  # (B, H*W)
    truth = target.detach().long().flatten(1).to(pred.device)  # (B, H*W)
    scene = torch.arange(B, device=pred.device)[:, None] * (C * C)  # one bincount for the batch
    cells = torch.bincount((scene + pred * C + truth).flatten(), minlength=B * C * C)
    confusion = cells.view(B, C, C)  # [b, predicted, true]
    inter = confusion.diagonal(dim1=1, dim2=2)  # (B, C)
    union = confusion.sum(dim=2) + confusion.sum(dim=1) - inter
    return inter.cpu().numpy().astype(np.int64), union.cpu().numpy().astype(np.int64)


def field_errors(fields: Tensor, u_risk: Tensor, u_lane: Tensor) -> tuple[np.ndarray, np.ndarray]:
    """(B, 2) absolute-error sums and (B, 2) finite target cells of the destandardised
    predicted fields (B, 2, Hf, Wf) against the targets (B, Hf, Wf) x 2 (risk, lane)."""
    target = torch.stack([u_risk, u_lane], dim=1).to(fields.device).float()  # (B, 2, Hf, Wf)
    if target.shape != fields.shape:
        raise ValueError(f"predicted fields {tuple(fields.shape)} vs targets "
                         f"{tuple(target.shape)}")  # fmt: skip
    finite = torch.isfinite(target)
    error = torch.where(finite, (fields.detach().float() - target).abs(), 0.0)
    abs_sum = error.sum(dim=(2, 3)).double().cpu().numpy()
    return abs_sum, finite.sum(dim=(2, 3)).cpu().numpy().astype(np.int64)


def scene_counts(out: Mapping[str, Tensor], batch: Mapping[str, Tensor],
                 fields: Tensor | None = None) -> dict[str, np.ndarray]:  # fmt: skip
    """Per-scene count columns, each (B,), for what the model outputs and the batch holds.

    out: a forward's (or the perception's) outputs; fields: the destandardised predicted fields
    (B, 2, Hf, Wf), or None. A part is absent when its prediction or target is (no pedestrian
    head, ground-truth perception, a model without a flow head, a cache without pedestrians)."""
    columns: dict[str, np.ndarray] = {}
    for cls, keys in _DETECTION_KEYS.items():
        if keys[0] in out and all(k in batch for k in keys[2:]):
            counts = detection_counts(out[keys[0]], out[keys[1]], batch[keys[2]], batch[keys[3]])
            for j, kind in enumerate(("tp", "fp", "fn")):
                columns[f"{kind}_{cls}"] = counts[:, j]
    if "bev_semantic_logits" in out and "bev_semantic" in batch:
        inter, union = semantic_counts(out["bev_semantic_logits"], batch["bev_semantic"])
        for c, name in enumerate(BEV_CLASSES[: inter.shape[1]]):
            columns[f"bev_inter_{name}"], columns[f"bev_union_{name}"] = inter[:, c], union[:, c]
    if fields is not None and "u_risk" in batch and "u_lane" in batch:
        abs_sum, cells = field_errors(fields, batch["u_risk"], batch["u_lane"])
        for f, name in enumerate(FIELDS):
            columns[f"field_abs_{name}"] = abs_sum[:, f]
            columns[f"field_cells_{name}"] = cells[:, f]
    return columns


def _ratio(numerator: Any, denominator: Any) -> Any:
    """numerator / denominator, NaN where the denominator is 0 (floats or arrays)."""
    num, den = np.asarray(numerator, np.float64), np.asarray(denominator, np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)
    return float(ratio) if ratio.ndim == 0 else ratio


def _nanmean(values: list[Any]) -> Any:
    stacked = np.stack([np.asarray(v, np.float64) for v in values])  # (classes, ...)
    present = np.isfinite(stacked)
    total = np.where(present, stacked, 0.0).sum(axis=0)
    return _ratio(total, present.sum(axis=0))


def metrics_from_totals(totals: Mapping[str, Any]) -> dict[str, Any]:
    """DESIGN.md's metric names from count columns summed over scenes: one float each, or, given
    arrays of sums (one per bootstrap resample), one array each."""
    out: dict[str, Any] = {}
    for cls in DETECTION_CLASSES:
        if f"tp_{cls}" in totals:
            tp, fp, fn = (np.asarray(totals[f"{k}_{cls}"]) for k in ("tp", "fp", "fn"))
            out[f"det_precision_{cls}"] = _ratio(tp, tp + fp)
            out[f"det_recall_{cls}"] = _ratio(tp, tp + fn)
    ious = []
    for name in BEV_CLASSES:
        if f"bev_union_{name}" in totals:
            iou = _ratio(totals[f"bev_inter_{name}"], totals[f"bev_union_{name}"])
            out[f"bev_iou_{name}"] = iou
            ious.append(iou)
    if ious:  # the mean over the classes seen in prediction or ground truth
        out["bev_miou"] = _nanmean(ious)
    for name in FIELDS:
        if f"field_cells_{name}" in totals:
            out[f"field_mae_{name}"] = _ratio(totals[f"field_abs_{name}"],
                                              totals[f"field_cells_{name}"])  # fmt: skip
    return out


class PerceptionTally:
    """Per-scene count columns over batches; `metrics()` the exact aggregate of all of them."""

    def __init__(self) -> None:
        self.tokens: list[str] = []
        self.columns: dict[str, list[np.ndarray]] = {}

    def add(self, tokens: list[str], columns: Mapping[str, np.ndarray]) -> None:
        if not columns:
            return
        if self.columns and set(columns) != set(self.columns):
            raise ValueError(f"count columns changed: {sorted(columns)} vs {sorted(self.columns)}")
        self.tokens += list(tokens)
        for name, values in columns.items():
            self.columns.setdefault(name, []).append(np.asarray(values))

    def __len__(self) -> int:
        return len(self.tokens)

    def table(self) -> dict[str, np.ndarray]:
        """Column -> (N,) per-scene values, in the order scenes were added."""
        return {name: np.concatenate(parts) for name, parts in self.columns.items()}

    def metrics(self) -> dict[str, float]:
        return metrics_from_totals({k: float(v.sum()) for k, v in self.table().items()})
