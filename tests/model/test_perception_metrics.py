"""Perception metrics on hand-built predictions whose answers are known."""

from __future__ import annotations

import math

import numpy as np
import torch

from flowdrive_pipeline.cache import targets
from flowdrive_pipeline.model.perception_metrics import (
    BEV_CLASSES,
    PerceptionTally,
    detection_counts,
    field_errors,
    matched_pairs,
    metrics_from_totals,
    scene_counts,
    semantic_classes,
    semantic_counts,
)

SURE, NEVER = 5.0, -5.0  # logits: existence probability ~0.99 / ~0.01


def boxes_and_logits(centres: list[tuple[float, float]], logits: list[float]):
    """(1, A, 5) boxes at the given centres, (1, A) logits."""
    boxes = torch.zeros(1, len(centres), 5)
    boxes[0, :, :2] = torch.tensor(centres)
    boxes[0, :, 3:] = torch.tensor([4.5, 2.0])
    return boxes, torch.tensor([logits])


def ground_truth(centres: list[tuple[float, float]], slots: int = 30):
    states = torch.zeros(1, slots, 5)
    labels = torch.zeros(1, slots, dtype=torch.bool)
    states[0, : len(centres), :2] = torch.tensor(centres)
    labels[0, : len(centres)] = True
    return states, labels


def test_bev_class_names_follow_the_cache_constants() -> None:
    assert len(BEV_CLASSES) == targets.NUM_BEV_CLASSES
    assert BEV_CLASSES.index("centerline") == targets.CENTERLINE
    assert BEV_CLASSES.index("static_object") == targets.STATIC_OBJECT
    assert BEV_CLASSES.index("vehicle") == targets.VEHICLE
    assert BEV_CLASSES.index("pedestrian") == targets.PEDESTRIAN


def test_a_box_1_m_off_counts_and_one_3_m_off_does_not() -> None:
    gt = ground_truth([(10.0, 0.0), (20.0, 5.0)])
    boxes, logits = boxes_and_logits([(11.0, 0.0), (20.0, 8.0)], [SURE, SURE])
    tp, fp, fn = detection_counts(boxes, logits, *gt)[0]
    assert (tp, fp, fn) == (1, 1, 1)  # 1 m off matched; 3 m off: a false positive and a miss


def test_an_unsure_prediction_and_an_agent_at_40_m_are_ignored() -> None:
    gt = ground_truth([(10.0, 0.0), (40.0, 0.0)])  # the second is out of range
    boxes, logits = boxes_and_logits([(10.0, 0.5), (10.2, 0.0), (-5.0, 3.0)],
                                     [SURE, NEVER, NEVER])  # fmt: skip
    assert detection_counts(boxes, logits, *gt)[0].tolist() == [1, 0, 0]


def test_matching_is_one_to_one_and_finds_the_most_pairs() -> None:
    # greedy nearest-first would pair p0 with g1 (0.5 m) and leave g0 (1.9 m from p0) unmatched
    pred = np.array([[0.0, 0.0], [0.0, 2.4]])
    gt = np.array([[-1.9, 0.0], [0.0, 0.5]])
    assert matched_pairs(pred, gt) == 2
    assert matched_pairs(np.zeros((2, 2)), np.zeros((1, 2))) == 1  # one truth, one match
    assert matched_pairs(np.zeros((0, 2)), gt) == 0


def test_precision_recall_from_summed_counts() -> None:
    tally = PerceptionTally()
    tally.add(["a"], {"tp_vehicle": np.array([2]), "fp_vehicle": np.array([2]),
                      "fn_vehicle": np.array([0])})  # fmt: skip
    tally.add(["b"], {"tp_vehicle": np.array([0]), "fp_vehicle": np.array([0]),
                      "fn_vehicle": np.array([3])})  # fmt: skip
    m = tally.metrics()
    assert m["det_precision_vehicle"] == 0.5 and m["det_recall_vehicle"] == 0.4
    assert "det_precision_pedestrian" not in m  # no pedestrian head: absent, not zero
    silent = metrics_from_totals({"tp_vehicle": 0, "fp_vehicle": 0, "fn_vehicle": 4})
    assert math.isnan(silent["det_precision_vehicle"]) and silent["det_recall_vehicle"] == 0.0


def test_iou_of_hand_made_masks() -> None:
    target = torch.zeros(1, 4, 4, dtype=torch.long)
    target[0, :2] = 1  # road: top two rows (8 cells)
    pred_class = torch.zeros(1, 4, 4, dtype=torch.long)
    pred_class[0, 1:3] = 1  # road predicted on rows 1-2: 4 cells shared, union 12
    logits = torch.nn.functional.one_hot(pred_class, 7).permute(0, 3, 1, 2).float()
    inter, union = semantic_counts(logits, target)
    assert inter[0, :2].tolist() == [4, 4] and union[0, :2].tolist() == [12, 12]
    assert union[0, 2:].sum() == 0
    m = metrics_from_totals({f"bev_{k}_{n}": float(v[0, c]) for k, v in
                             (("inter", inter), ("union", union))
                             for c, n in enumerate(BEV_CLASSES)})  # fmt: skip
    assert m["bev_iou_road"] == m["bev_iou_background"] == 4 / 12
    assert math.isnan(m["bev_iou_vehicle"])  # in neither: undefined, left out of the mean
    assert m["bev_miou"] == 4 / 12


def test_iou_sums_over_scenes_not_averages() -> None:
    a = torch.ones(1, 2, 2, dtype=torch.long)  # scene a: 4 road cells, all found
    b = torch.ones(1, 4, 4, dtype=torch.long)  # scene b: 16 road cells, none found
    hit = torch.nn.functional.one_hot(a, 7).permute(0, 3, 1, 2).float()
    miss = torch.zeros(1, 7, 4, 4)  # argmax: background everywhere
    tally = PerceptionTally()
    for tok, logits, target in (("a", hit, a), ("b", miss, b)):
        inter, union = semantic_counts(logits, target)
        tally.add([tok], {"bev_inter_road": inter[:, 1], "bev_union_road": union[:, 1]})
    assert tally.metrics()["bev_iou_road"] == 4 / 20


def test_field_mae_of_known_fields() -> None:
    fields = torch.zeros(1, 2, 2, 2)
    fields[0, 1] = 10.0
    risk = torch.tensor([[[1.0, -1.0], [0.5, 0.5]]])  # |error| sums to 3 over 4 cells
    lane = torch.full((1, 2, 2), 12.0)
    lane[0, 0, 0] = float("nan")  # not a target cell
    abs_sum, cells = field_errors(fields, risk, lane)
    assert abs_sum[0].tolist() == [3.0, 6.0] and cells[0].tolist() == [4, 3]
    m = metrics_from_totals({"field_abs_risk": 3.0, "field_cells_risk": 4,
                             "field_abs_lane": 6.0, "field_cells_lane": 3})  # fmt: skip
    assert m["field_mae_risk"] == 0.75 and m["field_mae_lane"] == 2.0


def test_scene_counts_take_what_the_model_outputs() -> None:
    boxes, logits = boxes_and_logits([(5.0, 0.0)], [SURE])
    gt_states, gt_labels = ground_truth([(5.5, 0.0)], slots=1)
    batch = {"agent_states": gt_states, "agent_labels": gt_labels,
             "pedestrian_states": gt_states, "pedestrian_labels": gt_labels,
             "bev_semantic": torch.zeros(1, 4, 4, dtype=torch.long)}  # fmt: skip
    out = {"agent_boxes": boxes, "agent_logits": logits,
           "bev_semantic_logits": torch.zeros(1, 7, 4, 4)}  # fmt: skip
    columns = scene_counts(out, batch)
    assert columns["tp_vehicle"].tolist() == [1]
    assert "tp_pedestrian" not in columns  # no pedestrian head
    assert "field_abs_risk" not in columns  # no fields
    assert columns["bev_inter_background"].tolist() == [16]
    ground_truth_perception = scene_counts({}, batch)  # no perception outputs at all
    assert ground_truth_perception == {}


def test_semantic_classes_are_argmax_with_ties_to_the_first_class() -> None:
    g = torch.Generator().manual_seed(0)
    logits = torch.randint(0, 3, (2, 7, 6, 5), generator=g).float()  # many ties
    assert torch.equal(semantic_classes(logits), logits.argmax(dim=1))


def test_semantic_counts_equal_a_per_class_mask_count() -> None:
    g = torch.Generator().manual_seed(1)
    logits = torch.randn(3, 7, 8, 16, generator=g)
    target = torch.randint(0, 7, (3, 8, 16), generator=g)
    inter, union = semantic_counts(logits, target)
    pred = logits.argmax(dim=1)
    for b in range(3):
        for c in range(7):
            p, t = pred[b] == c, target[b] == c
            assert inter[b, c] == int((p & t).sum()) and union[b, c] == int((p | t).sum())
