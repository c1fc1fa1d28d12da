"""Trajectories -> the nine EPDMS sub-metrics and the per-frame EPDMS.

navsim `evaluate/pdm_score.py::pdm_score` (proposal 0 = cached PDM-Closed, the agent after it,
both re-simulated; human false-positive filter since navsim issue #151) and
`run_pdm_score_one_stage.py::compute_final_scores` (EC weight 0 when a frame has no
predecessor). Reference navsim_v2_metrics.md §1.1-§1.2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flowdrive_pipeline.metric_cache.cache import MetricCache
from flowdrive_pipeline.metric_cache.scene_prep import SceneBatch, ScenePrep
from flowdrive_pipeline.metric_cache.scorer import score_batch
from flowdrive_pipeline.pdm.comfort import two_frame_extended_comfort
from flowdrive_pipeline.pdm.simulation import (
    initial_state_array,
    interpolate_poses,
    resample_reference,
    simulate_lqr_bicycle,
    simulate_many,
)
from flowdrive_pipeline.pdm.submetrics import (
    FILTERED,
    FROM_STATES,
    MULTIPLIERS,
    SUB_METRICS,
)

# Bump when a sub-metric, the aggregation or the simulation changes what a trajectory scores
# (evaluations made by another version are never reused); then run scripts/regen_golden.py.
SCORER_VERSION = "2"  # 2: the simulation reproduces navsim to 1e-13 m (7033d67)
PROGRESS_DISTANCE_THRESHOLD = 5.0  # m
# Scenes per scoring pass: bounds the memory of its (scenes x proposals x steps x tracks)
# arrays on long logs; pairs never cross scenes, so any split gives the same bits. The
# simulation stays one batch per call, as its least squares give other last bits for another
# number of rows.
SCORE_BATCH_SCENES = 64


@dataclass
class TrajectoryScores:
    """K scored trajectories of one scene: `metrics[name]` (K,) without EC, states (K, 41, 11)."""

    metrics: dict[str, np.ndarray]
    states: np.ndarray


def scene_references(cache: MetricCache, local_poses: np.ndarray) -> np.ndarray:
    """(K, 8, 3) agent poses -> (K + 2, 41, 3) global references: PDM-Closed, the K agents, and
    the logged human future (for the false-positive filter)."""
    return scene_references_many([cache], [local_poses])[0]


def scene_references_many(caches: list[MetricCache], local_poses: list[np.ndarray]) -> np.ndarray:
    """scene_references of S scenes with K agents each, interpolated at once (every scene at its
    own pose and timestamp) -> (S, K + 2, 41, 3)."""
    local = np.stack([
        np.concatenate([p, c.human_trajectory[None]])  # agents, then human
        for c, p in zip(caches, local_poses, strict=True)
    ])  # (S, K + 1, 8, 3)
    egos = np.stack([c.ego_state[:3] for c in caches])  # (S, 3)
    timestamps = np.asarray([c.timestamp for c in caches], np.int64)
    agents_and_human = interpolate_poses(local, egos, timestamp_us=timestamps)
    pdm = resample_reference(np.stack([c.pdm_trajectory for c in caches]), timestamps)
    return np.concatenate([pdm, agents_and_human], 1)


def score_simulated(
    cache: MetricCache, prep: ScenePrep, states: np.ndarray, human_filter: bool = True
) -> TrajectoryScores:
    """Sub-metrics (EC excluded) of the K agents in simulated `states` (K + 2, 41, 11).

    Each agent is normalised against the PDM-Closed reference exactly as navsim's lone agent
    proposal: EP = raw / max(PDM raw x multiplier, own raw x multiplier) above 5 m, else 1.
    The human is scored as a lone proposal without history (HC 1, EP > 0; §1.2), so one
    batched `score_states` call serves all three roles; the human's HC is never used.
    """
    return score_simulated_batch([cache], SceneBatch.of([prep]), states, human_filter)[0]


def score_simulated_batch(
    caches: list[MetricCache], batch: SceneBatch, states: np.ndarray, human_filter: bool = True
) -> list[TrajectoryScores]:
    """score_simulated of S scenes at once: `states` (S * (K + 2), 41, 11), scene-major, each
    scene's PDM-Closed, K agents and human; one TrajectoryScores per scene."""
    num_s = len(caches)
    per_scene = states.shape[0] // num_s  # K + 2
    agents = slice(1, per_scene - 1)
    sub = score_batch(states, batch, [c.past_human_states for c in caches], comfort_rows=agents)
    rows = {name: getattr(sub, name).reshape(num_s, per_scene) for name in FROM_STATES}
    metrics = {name: rows[name][:, agents] for name in FROM_STATES}  # (S, K) each
    progress = sub.progress.reshape(num_s, per_scene)
    multiplier = sub.multiplier.reshape(num_s, per_scene)
    pdm_norm = progress[:, :1] * multiplier[:, :1]  # (S, 1)
    raw = progress[:, agents]
    norm = np.maximum(pdm_norm, raw * multiplier[:, agents])
    with np.errstate(divide="ignore", invalid="ignore"):
        metrics["ep"] = np.where(
            norm > PROGRESS_DISTANCE_THRESHOLD, np.clip(raw / norm, 0.0, 1.0), 1.0
        )
    if human_filter:
        human = {name: rows[name][:, -1] for name in FROM_STATES}  # (S,) each
        human["hc"], human["ep"] = np.ones(num_s), np.ones(num_s)  # a lone proposal, no history
        for name in FILTERED:
            metrics[name] = np.where((human[name] == 0.0)[:, None], 1.0, metrics[name])
    scene_states = states.reshape(num_s, per_scene, *states.shape[1:])[:, agents]
    return [
        TrajectoryScores({name: m[s] for name, m in metrics.items()}, scene_states[s])
        for s in range(num_s)
    ]


def score_trajectories(
    cache: MetricCache, prep: ScenePrep, local_poses: np.ndarray, human_filter: bool = True
) -> TrajectoryScores:
    """(K, 8, 3) ego-frame trajectories of one scene -> their sub-metrics (EC excluded)."""
    refs = scene_references(cache, local_poses)
    states = simulate_lqr_bicycle(refs, initial_state_array(cache.ego_state))
    return score_simulated(cache, prep, states, human_filter)


def score_scenes(
    caches: list[MetricCache],
    poses: list[np.ndarray],
    human_filter: bool = True,
    preps: list[ScenePrep] | None = None,
) -> list[TrajectoryScores]:
    """Several scenes with one batched simulation and batched scoring passes (per proposal
    count, SCORE_BATCH_SCENES scenes each), which amortise the per-call overhead over the
    scenes; `preps` default: each cache's ScenePrep.from_cache (log replay)."""
    by_count: dict[int, list[int]] = {}
    for i, p in enumerate(poses):
        by_count.setdefault(len(p), []).append(i)
    refs: dict[int, np.ndarray] = {}
    for idx in by_count.values():
        scene_refs = scene_references_many([caches[i] for i in idx], [poses[i] for i in idx])
        refs.update(zip(idx, scene_refs, strict=True))
    states = simulate_many([refs[i] for i in range(len(caches))], [c.ego_state for c in caches])
    scores: dict[int, TrajectoryScores] = {}
    passes = [
        group[start : start + SCORE_BATCH_SCENES]
        for group in by_count.values()
        for start in range(0, len(group), SCORE_BATCH_SCENES)
    ]
    for idx in passes:
        batch = (
            SceneBatch.from_caches([caches[i] for i in idx])
            if preps is None
            else SceneBatch.of([preps[i] for i in idx])
        )
        scored = score_simulated_batch(
            [caches[i] for i in idx], batch, np.concatenate([states[i] for i in idx]), human_filter
        )
        scores.update(zip(idx, scored, strict=True))
    return [scores[i] for i in range(len(caches))]


def epdms(metrics: dict[str, np.ndarray]) -> np.ndarray:
    """prod(multipliers) x weighted mean of the weighted metrics (submetrics.SUB_METRICS):
    NC·DAC·DDC·TLC × (5·EP + 5·TTC + 2·LK + 2·HC + 2·EC) / 16; a NaN EC has weight 0 (/14)."""
    mult = np.prod([metrics[name] for name in MULTIPLIERS], axis=0)
    total, denom = 0.0, 0.0
    for metric in SUB_METRICS:
        if metric.role != "weighted":
            continue
        value = metrics[metric.name]
        if metric.nan_drops_weight:
            defined = ~np.isnan(value)
            total = total + np.where(defined, metric.weight * np.nan_to_num(value), 0.0)
            denom = denom + np.where(defined, metric.weight, 0.0)
        else:
            total, denom = total + metric.weight * value, denom + metric.weight
    return mult * total / denom


def extended_comfort(current: np.ndarray, previous: np.ndarray | None) -> np.ndarray:
    """EC of (K, 41, 11) current-frame states against the previous frame's selected states
    (41, 11); NaN when there is no previous frame."""
    if previous is None:
        return np.full(current.shape[0], np.nan)
    prev = np.broadcast_to(previous, current.shape)
    return two_frame_extended_comfort(current, prev)


def extended_comfort_scenes(
    current: np.ndarray, previous: list[np.ndarray | None]
) -> np.ndarray:
    """EC (S, K) of S scenes' (S, K, 41, 11) states, each against its previous frame's selected
    states (41, 11) or None (NaN); per scene the arithmetic of extended_comfort."""
    ec = np.full(current.shape[:2], np.nan)
    has = [s for s, prev in enumerate(previous) if prev is not None]
    if has:
        prev = np.stack([previous[s] for s in has])[:, None]  # (S', 1, 41, 11)
        ec[has] = two_frame_extended_comfort(
            current[has], np.broadcast_to(prev, (len(has), *current.shape[1:]))
        )
    return ec
