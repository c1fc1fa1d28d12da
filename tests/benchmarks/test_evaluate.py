"""benchmarks/evaluate.py --navsim-python: reading navsim_timing.py's JSON, running it in another
interpreter (a fake one here: the tests never need navsim), alternating passes, same-run ratios."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from flowdrive_pipeline.navsim.splits import SplitSpec

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "evaluate.py"
spec = importlib.util.spec_from_file_location("evaluate_bench", SCRIPT)
evaluate = importlib.util.module_from_spec(spec)
sys.modules[spec.name] = evaluate  # its dataclasses look their module up by name
spec.loader.exec_module(evaluate)

RESULT = {"cache_ms": {"a": 200.0, "b": 300.0}, "score_ms": {"a": 40.0, "b": 60.0},
          "failures": {}, "scenes": 2, "tokens": 2}  # fmt: skip

# A stand-in for navsim's interpreter running navsim_timing.py: it echoes what it was given
# (the filter's tokens, navsim's variables) in the JSON a real run prints.
FAKE_NAVSIM = """
import json, os, sys
spec = json.load(open(sys.argv[sys.argv.index("--filter") + 1]))
print("Loading logs: 100%|##########| 2/2")
print(json.dumps({"cache_ms": {t: 100.0 for t in spec["tokens"]},
                  "score_ms": {t: 20.0 for t in spec["tokens"]}, "failures": {},
                  "env": {k: os.environ.get(k) for k in ("OPENSCENE_DATA_ROOT",
                          "NUPLAN_MAPS_ROOT", "NUPLAN_MAP_VERSION", "OMP_NUM_THREADS",
                          "PYTHONPATH")}}))
"""


def test_the_json_on_the_last_line_is_read_after_navsim_output() -> None:
    timing = evaluate.read_navsim_json("Loading logs: 100%\nINFO something\n"
                                       + json.dumps(RESULT) + "\n\n")  # fmt: skip
    assert timing.cache_ms == {"a": 200.0, "b": 300.0}
    assert timing.ms_per_scene == 250.0 and timing.ms_per_token == 50.0


@pytest.mark.parametrize("stdout", ["", "Traceback ...\nKeyError: 'x'", '{"cache_ms": {}}'])
def test_output_without_a_timing_json_is_a_one_line_error(stdout: str) -> None:
    with pytest.raises(SystemExit, match="navsim-venv/python: no timing JSON"):
        evaluate.read_navsim_json(stdout, "navsim-venv/python")


def test_a_run_that_timed_no_scene_is_an_error() -> None:
    empty = {"cache_ms": {}, "score_ms": {}, "failures": {"a": "ValueError: no route"}}
    with pytest.raises(SystemExit, match="timed no scene.*no route"):
        evaluate.read_navsim_json(json.dumps(empty))


def test_passes_alternate_ours_then_navsim() -> None:
    calls: list[str] = []
    printed: list[int] = []

    def ours() -> str:
        calls.append("ours")
        return f"ours{len(calls)}"

    def navsim() -> str:
        calls.append("navsim")
        return f"navsim{len(calls)}"

    results = evaluate.alternate(3, ours, navsim, on_pass=lambda i, a, b: printed.append(i))
    assert calls == ["ours", "navsim"] * 3
    assert results == [("ours1", "navsim2"), ("ours3", "navsim4"), ("ours5", "navsim6")]
    assert printed == [1, 2, 3]


def test_the_fake_navsim_command_gets_the_filter_and_navsims_variables(tmp_path: Path) -> None:
    fake = tmp_path / "fake_navsim_timing.py"
    fake.write_text(FAKE_NAVSIM)
    split = SplitSpec(name="navtest", data_split="test", num_future_frames=8, frame_interval=None)
    scenes = [SimpleNamespace(token=t, log_name=log) for t, log in
              (("t1", "log-b"), ("t2", "log-a"), ("t3", "log-b"))]  # fmt: skip
    filt = evaluate.navsim_filter(split, scenes)
    assert filt["log_names"] == ["log-a", "log-b"] and filt["tokens"] == ["t1", "t2", "t3"]
    assert filt["frame_interval"] is None and filt["num_future_frames"] == 8
    filter_path = tmp_path / "filter.json"
    filter_path.write_text(json.dumps(filt))
    env = evaluate.navsim_env(tmp_path / "raw", tmp_path / "raw" / "maps", tmp_path)
    timing = evaluate.run_navsim(Path(sys.executable), fake, filter_path, env)
    assert sorted(timing.cache_ms) == ["t1", "t2", "t3"] and timing.ms_per_token == 20.0


def test_navsims_variables_point_at_the_world_without_our_path(monkeypatch, tmp_path) -> None:
    monkeypatch.setenv("PYTHONPATH", "/work/ours")
    monkeypatch.setenv("OMP_NUM_THREADS", "8")
    env = evaluate.navsim_env(tmp_path / "raw", tmp_path / "maps", tmp_path)
    assert env["OPENSCENE_DATA_ROOT"] == str(tmp_path / "raw")
    assert env["NUPLAN_MAPS_ROOT"] == str(tmp_path / "maps")
    assert env["NUPLAN_MAP_VERSION"] == "nuplan-maps-v1.0"
    assert env["OMP_NUM_THREADS"] == "1" and "PYTHONPATH" not in env


def test_a_failing_navsim_command_is_a_one_line_error(tmp_path: Path) -> None:
    fake = tmp_path / "broken.py"
    fake.write_text("import sys\nsys.exit('OPENSCENE_DATA_ROOT not set')\n")
    with pytest.raises(SystemExit, match="broken.py: exit 1: OPENSCENE_DATA_ROOT not set"):
        evaluate.run_navsim(Path(sys.executable), fake, tmp_path / "f.json", {})


def test_same_run_ratios_are_navsims_ms_over_ours(capsys) -> None:
    ours = evaluate.WorldTiming({"navsim": 25.0, "ours": 20.0}, token_ms=1.25, tokens=2,
                                loop_ms=30.0)  # fmt: skip
    theirs = evaluate.NavsimTiming(RESULT["cache_ms"], RESULT["score_ms"], {"c": "boom"})
    ratios = evaluate.same_run_ratios(ours, theirs)
    assert ratios == {"scoring": 40.0, "cache (navsim PDM-Closed)": 10.0,
                      "cache (ours PDM-Closed)": 12.5}  # fmt: skip
    evaluate.print_pass(1, ours, theirs, ["a", "b", "c"], "navtest", 54.0, 238.0)
    evaluate.print_summary([(ours, theirs), (ours, theirs)])
    out = capsys.readouterr().out
    assert "same scenes timed: 2/3, navsim failures 1" in out
    assert "same-run ratio, scoring:  40.0x" in out
    assert "scoring:  40.0x -  40.0x  (40.0x, 40.0x)" in out


@pytest.mark.skipif(importlib.util.find_spec("navsim") is not None, reason="navsim installed")
def test_navsim_timing_outside_navsims_interpreter_says_which_to_use(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, str(evaluate.NAVSIM_TIMING), "--filter", "f.json"],
                          capture_output=True, text=True, cwd=tmp_path)  # fmt: skip
    assert proc.returncode == 1
    assert "run it with navsim's interpreter" in proc.stderr
