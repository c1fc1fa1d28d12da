"""Baseline agents: the PDM-Closed reference resampled to the predictions' 8 poses, ego frame."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from flowdrive_pipeline.errors import ConfigError
from flowdrive_pipeline.metrics.agents import AGENTS, agent_poses


def test_pdm_closed_poses_are_the_reference_at_half_seconds_in_the_ego_frame() -> None:
    # Ego at (100, 50) heading north; the reference drives north at 5 m/s for 4 s (41 steps).
    t = np.arange(41) * 0.1
    reference = np.stack([np.full(41, 100.0), 50.0 + 5.0 * t, np.full(41, np.pi / 2)], 1)
    cache = SimpleNamespace(pdm_trajectory=reference,
                            ego_state=np.array([100.0, 50.0, np.pi / 2, 5.0, 0, 0, 0]))
    poses = agent_poses("pdm-closed", cache)
    assert poses.shape == (8, 3)
    np.testing.assert_allclose(poses[:, 0], 2.5 * np.arange(1, 9), atol=1e-9)  # ahead
    np.testing.assert_allclose(poses[:, 1:], 0.0, atol=1e-9)  # on the ego's axis, same heading


def test_registry_names_the_agents() -> None:
    assert AGENTS == ("human", "constant-velocity", "pdm-closed")
    with pytest.raises(ConfigError):
        agent_poses("oracle", SimpleNamespace())
