"""Synthetic worlds shared by the synth tests (each built once per session): a metric-only
world, and a one-log world with its two-stage follow-ups."""

from __future__ import annotations

from pathlib import Path

import pytest

from flowdrive_pipeline.synth.followups import FollowupConfig, generate_followups
from flowdrive_pipeline.synth.stage import SynthConfig, run_synth
from flowdrive_pipeline.workspace import Workspace

# 6 logs x 48 frames: 35 scenes per log, 210 scenes in all (>= 200 for the expert checks).
WORLD = SynthConfig(
    logs=6, seed=0, frames_per_log=48, test_fraction=0.25, cameras="", lidar=False, workers=2
)
SCENES_PER_LOG = WORLD.frames_per_log - 13  # 4 history + 10 future frames, interval 1


@pytest.fixture(scope="session")
def metric_world(tmp_path_factory: pytest.TempPathFactory) -> Workspace:
    workspace = Workspace.at(Path(tmp_path_factory.mktemp("synth_world")) / "data")
    run_synth(WORLD, workspace)
    return workspace


# lateral x speed, 6 follow-ups; the unperturbed one is branch 3 (lateral 0, speed 1.0)
FOLLOWUPS = FollowupConfig(
    source_split="navtrain", lateral_offsets="-1.0,0.0,1.0", speed_factors="0.8,1.0", workers=1
)


@pytest.fixture(scope="session")
def followup_world(tmp_path_factory: pytest.TempPathFactory) -> Workspace:
    workspace = Workspace.at(Path(tmp_path_factory.mktemp("followups")) / "data")
    synth = SynthConfig(logs=1, seed=2, frames_per_log=20, test_fraction=0.0, cameras="CAM_F0",
                        width=64, height=36, lidar=False, workers=1)  # fmt: skip
    run_synth(synth, workspace)
    generate_followups(workspace, FollowupConfig(**{**FOLLOWUPS.__dict__, "groups_per_log": 1}))
    return workspace
