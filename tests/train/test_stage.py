"""train/stage.py: the run folder is written by one training at a time."""

from __future__ import annotations

from pathlib import Path

import pytest

from flowdrive_pipeline.errors import StoreLocked
from flowdrive_pipeline.locking import store_lock
from flowdrive_pipeline.train.config import load_experiment
from flowdrive_pipeline.train.stage import run_train
from flowdrive_pipeline.workspace import Workspace


def test_a_run_being_trained_refuses_a_second_training_into_it(tmp_path: Path) -> None:
    """Rank 0 holds the run folder's lock before it reads anything: a second `train --run R`
    fails at once instead of interleaving checkpoints with the first."""
    ws = Workspace.at(tmp_path / "data")
    with store_lock(ws.run_dir("r"), "the first training"), \
            pytest.raises(StoreLocked, match="train r"):  # fmt: skip
        run_train(load_experiment("tiny"), ws, "r", False)
