"""Prediction from a checkpoint: parquet with all modes, submission pickle, figures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from flowdrive_pipeline.errors import ConfigError
from flowdrive_pipeline.predict.stage import PredictConfig, run_prediction
from flowdrive_pipeline.predict.submission import load_submission
from flowdrive_pipeline.predictions import read_predictions
from flowdrive_pipeline.train.config import ExperimentConfig, TrainConfig
from flowdrive_pipeline.train.figures import project_to_strip
from flowdrive_pipeline.train.loop import run_training
from tests.model.fakes import FakeCache, fake_anchors, micro_config


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    run_dir = tmp_path_factory.mktemp("runs") / "micro"
    config = ExperimentConfig(
        name="micro",
        model=micro_config(),
        train=TrainConfig(epochs=1, batch_size=2, max_val_samples=2, threads=1),
    )
    run_training(config, run_dir, FakeCache(4), FakeCache(2), fake_anchors(), progress=False)
    return run_dir


def test_predictions_parquet_submission_and_figures(trained_run: Path) -> None:
    cfg = PredictConfig(split="navtest", batch_size=2, figures=1, submission=True)
    written = run_prediction(trained_run, FakeCache(3), cfg, torch.device("cpu"))
    pred = read_predictions(written["predictions"])
    assert len(pred.token) == 3 * 20  # every mode of every token
    tokens, counts = np.unique(pred.token[pred.selected], return_counts=True)
    assert tokens.tolist() == ["tok0000", "tok0001", "tok0002"] and (counts == 1).all()
    for tok in tokens:  # the selected mode is the highest-scoring one
        rows = pred.token == tok
        assert pred.score[rows & pred.selected][0] == pred.score[rows].max()
    sub = load_submission(written["submission"].read_bytes())  # read without navsim
    assert {
        "team_name",
        "authors",
        "email",
        "institution",
        "country / region",
        "first_stage_predictions",
    } <= set(sub)
    first = sub["first_stage_predictions"][0]
    assert set(first) == set(tokens) and first["tok0000"].poses.shape == (8, 3)
    figure = written["figure:tok0000"]
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_projection_puts_straight_ahead_on_the_front_camera_centre() -> None:
    uv = project_to_strip(np.array([[12.0, 0.0], [1.0, 0.0], [52.0, 0.0]]))
    assert len(uv) == 2  # the point behind the camera is dropped
    assert np.allclose(uv[:, 0], (1088 + 960) / 4)  # centre column of the f0 crop
    assert uv[0, 1] > uv[1, 1]  # nearer ground points are lower in the image


def test_tokens_subset_and_out_give_the_same_plans_as_the_full_split(
    trained_run: Path, tmp_path: Path
) -> None:
    """--seed fixes one start noise for every scene: a token's plan is the same whether it is
    predicted with the whole split (batch 2) or alone, in another order, written elsewhere."""
    full = run_prediction(
        trained_run, FakeCache(5), PredictConfig(batch_size=2), torch.device("cpu")
    )
    token_file = tmp_path / "tokens.txt"
    token_file.write_text("tok0003  # a comment\n\ntok0001\n")
    out = tmp_path / "elsewhere" / "subset.parquet"
    cfg = PredictConfig(batch_size=3, tokens=f"@{token_file}", out=str(out))
    subset = run_prediction(trained_run, FakeCache(5), cfg, torch.device("cpu"))
    assert subset["predictions"] == out and out.exists()
    a, b = read_predictions(full["predictions"]), read_predictions(out)
    assert sorted(set(b.token)) == ["tok0001", "tok0003"]
    for tok in ("tok0001", "tok0003"):
        np.testing.assert_allclose(b.poses[b.token == tok], a.poses[a.token == tok], atol=1e-5)
    other_seed = PredictConfig(batch_size=2, seed=1, out=str(tmp_path / "s1.parquet"))
    c = read_predictions(
        run_prediction(trained_run, FakeCache(5), other_seed, torch.device("cpu"))["predictions"]
    )
    assert not np.allclose(c.poses, a.poses)


def test_unknown_token_is_a_clear_error(trained_run: Path) -> None:
    cfg = PredictConfig(tokens="tok0001,nope")
    with pytest.raises(ConfigError, match="not among the valid cached scenes.*nope"):
        run_prediction(trained_run, FakeCache(3), cfg, torch.device("cpu"))


def test_blend_selection_writes_the_blend_as_the_selected_mode(
    tmp_path: Path, trained_run: Path
) -> None:
    """A run whose planner blends: the parquet holds the 20 candidates (the same as argmax's)
    and the blend as mode 20, selected, score NaN; the submission drives the blend."""
    ckpt = torch.load(trained_run / "checkpoints" / "last.pt", weights_only=False)
    ckpt["config"]["model"]["planner"]["selection"] = "blend"
    blend_run = tmp_path / "blend"
    (blend_run / "checkpoints").mkdir(parents=True)
    torch.save(ckpt, blend_run / "checkpoints" / "last.pt")
    cfg = PredictConfig(split="navtest", batch_size=2, submission=True)
    argmax = read_predictions(run_prediction(trained_run, FakeCache(3), cfg, torch.device("cpu"))
                              ["predictions"])  # fmt: skip
    written = run_prediction(blend_run, FakeCache(3), cfg, torch.device("cpu"))
    pred = read_predictions(written["predictions"])
    assert len(pred.token) == 3 * 21
    chosen = pred.selected
    assert (pred.mode[chosen] == 20).all() and np.isnan(pred.score[chosen]).all()
    candidates = pred.mode < 20
    np.testing.assert_array_equal(pred.poses[candidates], argmax.poses)
    first = load_submission(written["submission"].read_bytes())["first_stage_predictions"][0]
    np.testing.assert_allclose(first["tok0001"].poses, pred.poses[chosen][1], atol=1e-6)
