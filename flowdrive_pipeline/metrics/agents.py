"""Baseline agents in the predictions format: the logged human future, constant velocity and the
metric cache's PDM-Closed reference.

navsim `agents/human_agent.py` (the logged future, 8 poses at 0.5 s),
`agents/constant_velocity_agent.py` (the current ego-frame velocity held for 4 s), and
`pdm-closed`: the privileged PDM-Closed plan the cache stores as the EP normaliser (it sees the
map, the route, every agent's future and the lights), submitted as a prediction. It bounds what
a planner can score from the information in a scene.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flowdrive_pipeline.errors import ConfigError
from flowdrive_pipeline.geometry import global_to_local
from flowdrive_pipeline.metric_cache.cache import MetricCache
from flowdrive_pipeline.predictions import NUM_POSES, write_predictions

AGENTS: tuple[str, ...] = ("human", "constant-velocity", "pdm-closed")
PDM_STEPS_PER_POSE = 5  # the reference is at 10 Hz, predictions at 2 Hz


def human_poses(cache: MetricCache) -> np.ndarray:
    return np.asarray(cache.human_trajectory, np.float64)


def constant_velocity_poses(cache: MetricCache) -> np.ndarray:
    """(8, 3): the ego-frame velocity (vx, vy) held; heading along the velocity."""
    t = np.arange(1, NUM_POSES + 1) * 0.5
    vx, vy = cache.ego_state[3], cache.ego_state[4]
    heading = np.arctan2(vy, vx) if np.hypot(vx, vy) > 1e-3 else 0.0
    return np.stack([vx * t, vy * t, np.full(NUM_POSES, heading)], 1)


def pdm_closed_poses(cache: MetricCache) -> np.ndarray:
    """(8, 3): the cached PDM-Closed reference (41 global poses, 0..4 s) at 0.5 s, ego frame."""
    steps = np.arange(1, NUM_POSES + 1) * PDM_STEPS_PER_POSE
    return global_to_local(np.asarray(cache.pdm_trajectory, np.float64)[steps], cache.ego_state[:3])


def agent_poses(name: str, cache: MetricCache) -> np.ndarray:
    if name == "human":
        return human_poses(cache)
    if name == "constant-velocity":
        return constant_velocity_poses(cache)
    if name == "pdm-closed":
        return pdm_closed_poses(cache)
    raise ConfigError(f"unknown agent {name!r}; choose one of {', '.join(AGENTS)}")


def write_agent_predictions(name: str, caches: dict[str, MetricCache], path: Path) -> None:
    """One selected mode per cached token."""
    tokens = sorted(caches)
    poses = (
        np.stack([agent_poses(name, caches[t]) for t in tokens])
        if tokens
        else np.zeros((0, NUM_POSES, 3))
    )
    write_predictions(path, tokens, poses[:, None])
