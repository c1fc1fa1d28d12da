"""One metric-only synthetic world shared by the synth tests (built once per session)."""

from __future__ import annotations

from pathlib import Path

import pytest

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
