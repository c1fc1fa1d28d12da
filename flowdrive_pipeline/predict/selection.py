"""Which trajectory a multi-mode planner drives (`planner.selection`).

FlowDrive's planner outputs N candidates with confidence scores (eq. 8); the paper does not say
how one is chosen, and DiffusionDrive drives the most confident one:

- "argmax": the candidate with the highest score (the default).
- "blend": the candidates' mean weighted by score^(1/T), T = `planner.selection_temperature`
  (headings by their circular mean). It is written after the N candidates as mode N, with a NaN
  score (it is not a candidate) and `selected` set.

Why "blend" exists: EC (NAVSIM v2's two-frame extended comfort) compares the plan of a frame
with the plan of the frame 0.5 s earlier, and an argmax plan jumps whenever the winning
candidate changes or the winner's refinement jitters. On held-out navtrain of the demo world,
blending at T = 2 raised EC by 11-27 points on each of five FlowDrive variants (paired CIs
excluding 0) and EPDMS by -0.5 to +2.2 (each inside its CI): docs/perception.md.
"""

from __future__ import annotations

import numpy as np

from flowdrive_pipeline.model.config import SELECTIONS


def blend_candidates(poses: np.ndarray, scores: np.ndarray, temperature: float) -> np.ndarray:
    """(T, K, 8, 3) candidates, (T, K) scores in [0, 1] -> (T, 8, 3) score^(1/T)-weighted mean."""
    weights = np.clip(scores.astype(np.float64), 0.0, None) ** (1.0 / temperature)  # (T, K)
    total = weights.sum(axis=1, keepdims=True)
    uniform = np.full_like(weights, 1.0 / weights.shape[1])
    weights = np.where(total > 0, weights / np.where(total > 0, total, 1.0), uniform)
    w = weights[:, :, None]  # (T, K, 1)
    xy = (w[..., None] * poses[..., :2]).sum(axis=1)  # (T, 8, 2)
    heading = np.arctan2((w * np.sin(poses[..., 2])).sum(axis=1),
                         (w * np.cos(poses[..., 2])).sum(axis=1))  # fmt: skip  # (T, 8)
    return np.concatenate([xy, heading[..., None]], axis=-1).astype(poses.dtype)


def select_plans(
    poses: np.ndarray, scores: np.ndarray, selection: str, temperature: float = 2.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(T, K, 8, 3) poses, (T, K) scores -> (poses, scores, selected (T,) mode index) to write.

    "argmax" returns the inputs and the best index; "blend" appends the blend as mode K (score
    NaN) and selects it. A single-mode planner is returned as it is under either rule."""
    if selection not in SELECTIONS:
        raise ValueError(f"unknown selection {selection!r}; expected one of {SELECTIONS}")
    num_modes = poses.shape[1]
    if selection == "argmax" or num_modes == 1:
        return poses, scores, scores.argmax(axis=1)
    blended = blend_candidates(poses, scores, temperature)[:, None]  # (T, 1, 8, 3)
    nan = np.full((len(scores), 1), np.nan, dtype=scores.dtype)
    selected = np.full(len(scores), num_modes, dtype=np.int64)
    return np.concatenate([poses, blended], axis=1), np.concatenate([scores, nan], 1), selected
