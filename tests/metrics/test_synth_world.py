"""End to end on a `flowdrive synth` world: the human agent scores near 1 on every multiplier
and above curation's human threshold, constant velocity lower.

.venv/bin/pytest tests/metrics/test_synth_world.py -m slow     # ~30 s
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from flowdrive_pipeline.cli import _register, app


def _invoke(*args: str) -> None:
    result = CliRunner().invoke(app, list(args))
    assert result.exit_code == 0, result.output


@pytest.mark.slow
def test_human_beats_constant_velocity_on_a_synth_world(tmp_path: Path) -> None:
    _register()
    if "synth" not in {c.name for c in app.registered_commands}:
        pytest.skip("flowdrive synth is not available")
    ws = str(tmp_path / "data")
    _invoke(
        "synth",
        "-w",
        ws,
        "--logs",
        "2",
        "--frames-per-log",
        "40",  # 27 test scenes: with 24 frames one test log's 11 scenes can all be easy ones
        "--test-fraction",
        "0.5",
        "--no-cameras",
        "--no-lidar",
        "--workers",
        "1",
    )
    summaries = {}
    for agent in ("human", "constant-velocity"):
        _invoke(
            "evaluate",
            "--agent",
            agent,
            "--split",
            "navtest",
            "-w",
            ws,
            "--build-metric-cache",
            "--backend",
            "serial",
        )
        path = tmp_path / "data" / "runs" / agent / "eval" / "navtest_summary.json"
        summaries[agent] = json.loads(path.read_text())
    human, cv = summaries["human"], summaries["constant-velocity"]
    assert human["num_invalid"] == 0 and human["num_valid"] > 0
    assert all(human["means"][k] >= 0.98 for k in ("nc", "dac", "ddc", "tlc", "lk"))
    # Uncurated scenes: where the expert yields (jaywalkers, blockages, braking leaders) navsim's
    # EP scores it against PDM-Closed's progress, so the human's EPDMS can be ~0.86; NAVSIM-style
    # curation (`flowdrive curate`, human threshold 0.8) removes such scenes, and the curated demo
    # navtest scores the human at 0.95. Here: above that curation threshold.
    assert human["epdms"] >= 0.8
    assert cv["epdms"] < human["epdms"] - 0.05
