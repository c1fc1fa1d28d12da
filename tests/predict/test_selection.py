"""The plan a multi-mode planner drives: argmax, or the score-weighted blend."""

import numpy as np
import pytest

from flowdrive_pipeline.predict.selection import blend_candidates, select_plans


def straight(y: float, heading: float) -> np.ndarray:
    """(8, 3) poses 1 m apart along x at lateral offset y, all with `heading`."""
    return np.stack([np.arange(1, 9), np.full(8, y), np.full(8, heading)], -1).astype(np.float32)


def test_argmax_keeps_the_candidates_and_picks_the_best() -> None:
    poses = np.stack([straight(0.0, 0.0), straight(2.0, 0.0)])[None]  # (1, 2, 8, 3)
    scores = np.array([[0.3, 0.7]], np.float32)
    out_poses, out_scores, selected = select_plans(poses, scores, "argmax")
    assert out_poses is poses and out_scores is scores and selected.tolist() == [1]


def test_blend_weights_by_score_power_and_is_appended_as_the_selected_mode() -> None:
    poses = np.stack([straight(0.0, 0.0), straight(2.0, 0.0)])[None]
    scores = np.array([[0.2, 0.8]], np.float32)
    out_poses, out_scores, selected = select_plans(poses, scores, "blend", temperature=1.0)
    assert out_poses.shape == (1, 3, 8, 3) and selected.tolist() == [2]
    assert np.isnan(out_scores[0, 2]) and out_scores[0, :2].tolist() == pytest.approx([0.2, 0.8])
    np.testing.assert_allclose(out_poses[0, 2, :, 1], 1.6, atol=1e-6)  # 0.2 * 0 + 0.8 * 2
    # T = 2: weights sqrt(0.2), sqrt(0.8) -> 2 * 0.894 / (0.447 + 0.894) = 4/3 m
    half = blend_candidates(poses, scores, temperature=2.0)
    np.testing.assert_allclose(half[0, :, 1], 4.0 / 3.0, atol=1e-5)


def test_blend_averages_headings_on_the_circle() -> None:
    poses = np.stack([straight(0.0, np.pi - 0.1), straight(0.0, -np.pi + 0.1)])[None]
    blended = blend_candidates(poses, np.array([[0.5, 0.5]]), temperature=1.0)
    np.testing.assert_allclose(np.abs(blended[0, :, 2]), np.pi, atol=1e-5)  # not 0


def test_blend_of_zero_scores_is_the_plain_mean_and_one_mode_is_unchanged() -> None:
    poses = np.stack([straight(0.0, 0.0), straight(2.0, 0.0)])[None]
    np.testing.assert_allclose(blend_candidates(poses, np.zeros((1, 2)), 2.0)[0, :, 1], 1.0)
    single = poses[:, :1]
    out_poses, _, selected = select_plans(single, np.ones((1, 1), np.float32), "blend")
    assert out_poses is single and selected.tolist() == [0]


def test_unknown_selection_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown selection"):
        select_plans(np.zeros((1, 2, 8, 3)), np.zeros((1, 2)), "median")
