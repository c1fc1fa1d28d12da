from __future__ import annotations

from pathlib import Path

import pytest

from flowdrive_pipeline.report import sweep
from flowdrive_pipeline.report.grid import parse_grid
from flowdrive_pipeline.workspace import Workspace
from tests.report.test_tables import write_eval


def test_every_grid_point_runs_fields_train_predict_evaluate(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The orchestration: each point gets its own fields, run and evaluation, then one table."""
    workspace = Workspace.at(tmp_path)
    calls: list[tuple[str, dict]] = []

    def fake_fields(workspace: Path, split: str, point: dict) -> str:
        calls.append(("fields", {"split": split, **point}))
        return f"{split}-{point['sigma']:g}-{point['eta']:g}"

    def fake_train(**kwargs: object) -> None:
        calls.append(("train", kwargs))

    def fake_predict(**kwargs: object) -> None:
        calls.append(("predict", kwargs))

    def fake_evaluate(split: str, run: str, workspace: Path) -> None:
        calls.append(("evaluate", {"split": split, "run": run}))
        score = 0.5 + 0.01 * len(calls)
        write_eval(workspace / "runs" / run / "eval" / f"{split}.parquet", [score], [True], [1.0])

    monkeypatch.setattr(
        sweep, "fields_for", lambda ws, split, point: fake_fields(ws.root, split, point)
    )
    monkeypatch.setattr(sweep, "train_stage", fake_train)
    monkeypatch.setattr(sweep, "predict_stage", fake_predict)
    monkeypatch.setattr(sweep, "evaluate_stage", fake_evaluate)

    plan = sweep.SweepPlan(Path("tiny.toml"), "navtrain", "navtest", epochs=1)
    markdown = sweep.run_sweep(workspace, plan, parse_grid(["--sigma", "10", "20", "--eta", "1"]))

    kinds = [kind for kind, _ in calls]
    assert kinds == ["fields", "fields", "train", "predict", "evaluate"] * 2
    trains = [args for kind, args in calls if kind == "train"]
    assert trains[0]["run"] == "sweep-s10-e1-klat1-klon10"
    assert trains[0]["fields"] == "navtrain-10-1"  # trained on its own point's fields
    assert trains[1]["fields"] == "navtrain-20-1" and trains[1]["epochs"] == 1
    assert "| s20-e1-klat1-klon10 | 20 | 1 | 1 | 10 |" in markdown
    out = workspace.report_dir("sweep")
    assert (out / "sweep.md").exists() and (out / "sweep.png").exists()
