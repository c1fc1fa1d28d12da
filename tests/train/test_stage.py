"""train/stage.py: the run folder is written by one training at a time; a plan step continues
the training it was killed in."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from flowdrive_pipeline.errors import StoreLocked
from flowdrive_pipeline.locking import store_lock
from flowdrive_pipeline.train import loop, stage
from flowdrive_pipeline.train.checkpoint import load_checkpoint
from flowdrive_pipeline.train.config import load_experiment
from flowdrive_pipeline.train.stage import run_train
from flowdrive_pipeline.workspace import Workspace
from tests.model.fakes import FakeCache, fake_anchors
from tests.train.test_loop import micro_experiment


def test_a_run_being_trained_refuses_a_second_training_into_it(tmp_path: Path) -> None:
    """Rank 0 holds the run folder's lock before it reads anything: a second `train --run R`
    fails at once instead of interleaving checkpoints with the first."""
    ws = Workspace.at(tmp_path / "data")
    with store_lock(ws.run_dir("r"), "the first training"), \
            pytest.raises(StoreLocked, match="train r"):  # fmt: skip
        run_train(load_experiment("tiny"), ws, "r", False)


real_build = loop.build_trainer


def spy_on_resume(monkeypatch: pytest.MonkeyPatch) -> list[bool]:
    """The `resume` argument of every trainer built from now on (True: from a checkpoint)."""
    started: list[bool] = []
    monkeypatch.setattr(loop, "build_trainer",
                        lambda *a, **k: started.append(a[-1]) or real_build(*a, **k))  # fmt: skip
    return started


@pytest.fixture
def fake_stage(monkeypatch: pytest.MonkeyPatch) -> None:
    """The train stage on fake cache samples and anchors (no workspace artifacts to read)."""
    monkeypatch.setattr(stage, "stage_inputs", lambda ws, config: {"cache": "fake"})
    monkeypatch.setattr(stage, "training_datasets",
                        lambda ws, config: (FakeCache(8), FakeCache(2)))  # fmt: skip
    monkeypatch.setattr(stage, "load_anchors", lambda ws, k: fake_anchors())


def test_a_plan_step_continues_the_training_it_was_killed_in(
    tmp_path: Path, fake_stage: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Killed after epoch 1 of 2 (here: its second validation raises), the plan's train step
    resumes from the epoch-1 checkpoint and ends with the weights of a straight run."""
    ws = Workspace.at(tmp_path / "data")
    config = micro_experiment()
    run_train(config, ws, "straight", False)
    validations = []
    real = loop.validation_loss

    def dies_on_the_second(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
        validations.append(1)
        if len(validations) == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(loop, "validation_loss", dies_on_the_second)
    with pytest.raises(KeyboardInterrupt):
        run_train(micro_experiment(), ws, "killed", False, continue_interrupted=True)
    monkeypatch.setattr(loop, "validation_loss", real)
    started = spy_on_resume(monkeypatch)
    result = run_train(micro_experiment(), ws, "killed", False, continue_interrupted=True)
    assert started == [True] and result.summary["step"] == 8  # resumed, then finished
    a = load_checkpoint(ws.run_dir("straight") / "checkpoints" / "last.pt")["model"]
    b = load_checkpoint(ws.run_dir("killed") / "checkpoints" / "last.pt")["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_a_checkpoint_of_another_request_is_not_continued(
    tmp_path: Path, fake_stage: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    ws = Workspace.at(tmp_path / "data")
    run_train(micro_experiment(), ws, "r", False)
    (ws.run_dir("r") / "manifest.json").unlink()  # as if killed before its manifest
    started = spy_on_resume(monkeypatch)
    run_train(micro_experiment(epochs=3), ws, "r", False, continue_interrupted=True)
    assert started == [False]  # another request (3 epochs): trained from scratch
    run_train(micro_experiment(epochs=3), ws, "r", False)  # `flowdrive train`: up to date
    assert started == [False]

