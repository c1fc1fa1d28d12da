"""One metric-only synthetic world shared by the synth tests (built once per session)."""

from __future__ import annotations

from pathlib import Path

import pytest

from flowdrive_pipeline.synth.config import SynthConfig
from flowdrive_pipeline.synth.generate import generate_world
from flowdrive_pipeline.workspace import Workspace

# 8 logs x 40 frames: 27 scenes per log, 216 scenes in all (>= 200 for the expert checks).
WORLD = SynthConfig(
    logs=8, seed=0, frames_per_log=40, test_fraction=0.25, cameras="", lidar=False, workers=2
)


@pytest.fixture(scope="session")
def metric_world(tmp_path_factory: pytest.TempPathFactory) -> Workspace:
    workspace = Workspace.at(Path(tmp_path_factory.mktemp("synth_world")) / "data")
    generate_world(workspace, WORLD)
    return workspace
