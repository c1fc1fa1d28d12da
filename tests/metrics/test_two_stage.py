"""Known answers of the two-stage aggregation (navsim run_pdm_score.py, scene_aggregator.py)."""

from __future__ import annotations

import numpy as np
import pytest

from flowdrive_pipeline.metrics.two_stage import (
    SCORE_COLUMNS,
    SIGMA_SQUARED,
    StageScore,
    aggregate_group,
    pseudo_closed_loop_weights,
    two_stage_summary,
)


def _row(token: str, score: float, start=(0.0, 0.0), endpoint=(0.0, 0.0), nc: float = 1.0):
    metrics = {c: 1.0 for c in SCORE_COLUMNS}
    metrics["nc"], metrics["epdms"] = nc, score
    return StageScore(token, True, "", metrics, np.array(endpoint, float), np.array(start, float))


def test_weights_of_a_hand_built_group() -> None:
    # d^2 = 0, 0.2 and 0.4 m^2: exp(-d^2 / 0.2) = 1, e^-1, e^-2, normalised
    starts = np.array([[10.0, 0.0], [10.0, np.sqrt(0.2)], [10.0 + np.sqrt(0.4), 0.0]])
    w = pseudo_closed_loop_weights(np.array([10.0, 0.0]), starts)
    raw = np.exp(-np.array([0.0, 0.2, 0.4]) / (2 * SIGMA_SQUARED))
    np.testing.assert_allclose(w, raw / raw.sum())
    np.testing.assert_allclose(w.sum(), 1.0)


def test_far_endpoint_falls_back_to_uniform_weights() -> None:
    starts = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    np.testing.assert_allclose(pseudo_closed_loop_weights(np.array([500.0, 0.0]), starts), 0.25)
    nan_end = pseudo_closed_loop_weights(np.array([np.nan, np.nan]), starts)
    np.testing.assert_allclose(nan_end, 0.25)


def test_endpoint_at_one_start_puts_all_weight_on_it() -> None:
    # follow-ups 1.5 m apart (lateral / longitudinal perturbations); the plan ends at #2's start
    starts = np.array([[40.0, -1.5], [40.0, 0.0], [40.0, 1.5], [38.5, 0.0], [41.5, 0.0]])
    now = _row("now", 0.9, endpoint=(40.0, 1.5))
    prev = _row("prev", 0.9, endpoint=(36.0, 1.5))
    syn_now = [_row(f"n{i}", s, start=starts[i]) for i, s in enumerate([0.1, 0.2, 0.8, 0.3, 0.4])]
    syn_prev = [_row(f"p{i}", 0.5, start=starts[i] - [4.0, 0.0]) for i in range(5)]
    group = aggregate_group(now, prev, syn_now, syn_prev)
    assert group.weights_now[2] > 0.999
    assert group.stage_two_now["epdms"] == pytest.approx(0.8, abs=1e-3)
    assert group.combined["epdms"] == pytest.approx((0.9 * 0.8 + 0.9 * 0.5) / 2, abs=1e-3)


def test_stage_one_failure_zeroes_the_group() -> None:
    starts = [(10.0, 0.0), (10.0, 1.0), (10.0, -1.0), (9.0, 0.0), (11.0, 0.0)]
    syn_now = [_row(f"n{i}", 1.0, start=s) for i, s in enumerate(starts)]
    syn_prev = [_row(f"p{i}", 1.0, start=s) for i, s in enumerate(starts)]
    crash = aggregate_group(
        _row("now", 0.0, endpoint=(10.0, 0.0), nc=0.0), _row("prev", 0.0, nc=0.0), syn_now, syn_prev
    )
    assert crash.combined["epdms"] == 0.0 and crash.combined["nc"] == 0.0
    fine = aggregate_group(_row("now2", 1.0), _row("prev2", 1.0), syn_now, syn_prev)
    summary = two_stage_summary([crash, fine])
    assert summary["epdms"] == pytest.approx(0.5)  # mean over groups: (0 + 1) / 2
    assert summary["epdms_stage_one"] == pytest.approx(0.5)
    assert summary["epdms_stage_two"] == pytest.approx(1.0)


def test_an_invalid_follow_up_makes_its_group_nan_and_it_is_left_out() -> None:
    starts = [(0.0, float(i)) for i in range(5)]
    bad = [_row(f"n{i}", 1.0, start=s) for i, s in enumerate(starts)]
    bad[0] = StageScore("n0", False, "missing prediction", start=np.array(starts[0]))
    broken = aggregate_group(_row("a", 1.0), _row("b", 1.0), bad, bad)
    assert np.isnan(broken.combined["epdms"])
    ok = aggregate_group(_row("c", 0.6), _row("d", 0.6), bad[1:], bad[1:])
    summary = two_stage_summary([broken, ok])
    assert summary["epdms"] == pytest.approx(0.6) and summary["num_valid_groups"] == 1


def test_weights_figure_is_written(tmp_path) -> None:
    from flowdrive_pipeline.metrics.two_stage_figure import plot_weights

    starts = [(10.0, 0.0), (10.0, 1.0), (10.0, -1.0), (9.0, 0.0), (11.0, 0.0)]
    rows = [_row(f"n{i}", 0.9, start=s) for i, s in enumerate(starts)]
    group = aggregate_group(_row("now", 1.0, endpoint=(10.0, 0.2)), _row("prev", 1.0), rows, rows)
    plot_weights(tmp_path / "w.png", [group], "plan")
    assert (tmp_path / "w.png").read_bytes()[:4] == b"\x89PNG"
