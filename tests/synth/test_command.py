"""`flowdrive synth` / `show` at the CLI: malformed input gives one line, exit status 2."""

from __future__ import annotations

import inspect
import json
import pickle
import sys
from pathlib import Path

import pytest

from flowdrive_pipeline import cli
from flowdrive_pipeline.config import stage_defaults
from flowdrive_pipeline.navsim.splits import load_split
from flowdrive_pipeline.synth.command import synth
from flowdrive_pipeline.synth.stage import SCENARIO_PARAMS, SynthConfig
from flowdrive_pipeline.synth.traffic.scenarios.state import ScenarioRates
from flowdrive_pipeline.workspace import Workspace


def _run(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], *args: str
) -> tuple[int, str]:
    monkeypatch.setattr(sys, "argv", ["flowdrive", *args])
    with pytest.raises(SystemExit) as exc:
        cli.main()
    return int(exc.value.code or 0), capsys.readouterr().err


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--cameras", "CAM_X9"], "unknown camera"),
        (["--frames-per-log", "5"], "--frames-per-log must be >= 14"),
        (["--logs", "0"], "--logs must be >= 1"),
        (["--test-fraction", "1.5"], "--test-fraction"),
        (["--jaywalkers-per-min", "-1"], "jaywalkers_per_min = -1.0 must be >= 0"),
        (["--occluded-share", "1.5"], "occluded_share = 1.5 must be in [0, 1]"),
    ],
)
def test_bad_options_give_one_line(
    monkeypatch, capsys, tmp_path: Path, flags: list[str], message: str
) -> None:
    code, err = _run(monkeypatch, capsys, "synth", "-w", str(tmp_path), *flags)
    assert code == 2
    assert err.startswith("error: ") and message in err and err.count("\n") == 1
    assert not (tmp_path / "raw").exists()  # validated before any work


def test_synth_show_and_a_log_with_an_unknown_map(monkeypatch, capsys, tmp_path: Path) -> None:
    ws = tmp_path / "data"
    code, _ = _run(
        monkeypatch,
        capsys,
        "synth",
        "-w",
        str(ws),
        "--logs",
        "1",
        "--frames-per-log",
        "14",
        "--no-cameras",
        "--no-lidar",
        "--test-fraction",
        "0",
        "--workers",
        "1",
        "--cut-ins-per-min",
        "0",
    )
    assert code == 0
    out = capsys.readouterr()
    params = json.loads((ws / "raw" / "manifest.json").read_text())["params"]
    assert params["cut_ins_per_min"] == 0.0  # the flag; the rest from stages/synth.toml
    assert params["jaywalkers_per_min"] == stage_defaults("synth")["jaywalkers_per_min"]
    token = load_split("navtrain", Workspace.at(ws)).tokens[0]
    png = tmp_path / "scene.png"
    code, err = _run(
        monkeypatch, capsys, "show", token, "-w", str(ws), "--split", "navtrain", "--out", str(png)
    )
    assert code == 0 and png.stat().st_size > 1000, err
    code, err = _run(
        monkeypatch, capsys, "show", "0123456789abcdef", "-w", str(ws), "--split", "navtrain"
    )
    assert code == 2 and "no scene with token" in err and err.count("\n") == 1
    log = next((ws / "raw" / "navsim_logs" / "trainval").glob("*.pkl"))
    frames = pickle.loads(log.read_bytes())
    frames[0]["map_location"] = "mars"
    log.write_bytes(pickle.dumps(frames))
    code, err = _run(monkeypatch, capsys, "show", token, "-w", str(ws), "--split", "navtrain")
    assert code == 2 and "mars" in err and str(log) in err and err.count("\n") == 1
    del out


def test_every_scenario_parameter_is_a_flag_and_reaches_its_rate() -> None:
    flags = inspect.signature(synth).parameters
    assert all(name in flags for name in SCENARIO_PARAMS)
    values = {name: 0.1 * (i + 1) for i, name in enumerate(SCENARIO_PARAMS)}
    rates = SynthConfig(**values).scenario_rates
    assert list(vars(rates).values()) == pytest.approx(list(values.values()))
    assert len(vars(rates)) == len(vars(ScenarioRates()))
