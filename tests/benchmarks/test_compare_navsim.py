"""benchmarks/compare_navsim.py: joins our CSV with navsim's and counts agreement per column."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "compare_navsim.py"
spec = importlib.util.spec_from_file_location("compare_navsim", SCRIPT)
compare = importlib.util.module_from_spec(spec)
spec.loader.exec_module(compare)

HEADER = ["token", "valid", *compare.METRICS]
ONE = ["1.0"] * 9


def _write(path: Path, rows: list[list[str]], navsim: bool) -> Path:
    lines = [("," if navsim else "") + ",".join(HEADER)]
    for i, row in enumerate(rows):
        lines.append((f"{i}," if navsim else "") + ",".join(row))
    path.write_text("\n".join(lines) + "\n")
    return path


def test_agreement_counts_nan_and_summary_rows(tmp_path: Path, capsys) -> None:
    ours = _write(
        tmp_path / "ours.csv",
        [
            ["a", "True", *ONE[:4], "0.80", *ONE[5:8], "nan", "0.9"],
            ["b", "True", *ONE, "1.0"],
        ],
        navsim=False,
    )
    theirs = _write(
        tmp_path / "navsim.csv",
        [
            ["a", "True", *ONE[:4], "0.75", *ONE[5:8], "", "0.88"],  # EC NaN on both: agrees
            ["b", "True", *ONE, "1.0"],
            ["average_all_frames", "True", *ONE, "1.0"],  # navsim's summary row: ignored
        ],
        navsim=True,
    )
    compare.main([str(ours), str(theirs)])
    out = capsys.readouterr().out
    assert "2 joined tokens" in out
    rows = {line.split()[0]: line.split() for line in out.splitlines()[2:12]}
    assert rows["ego_progress"][1] == "1/2" and rows["ego_progress"][2] == "1"
    assert rows["two_frame_extended_comfort"][1] == "2/2"
    assert rows["no_at_fault_collisions"][1] == "2/2"
    assert "a: score 0.9000 vs 0.8800" in out


def test_a_file_without_the_columns_is_refused(tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("token,valid\na,True\n")
    with pytest.raises(SystemExit, match="missing columns"):
        compare.read_scores(bad)


def _two_stage(path: Path, rows: list[tuple[str, int, list[str]]]) -> Path:
    """navsim run_pdm_score.py's layout: every column twice, a token fills its own stage."""
    columns = [m for m in compare.METRICS if m != "score"]
    header = ["token", "valid", *(f"{m}_stage_{s}" for s in ("one", "two") for m in columns)]
    lines = ["," + ",".join([*header, "score"])]
    for i, (token, stage, values) in enumerate(rows):
        one = values[:9] if stage == 1 else [""] * 9
        two = values[:9] if stage == 2 else [""] * 9
        lines.append(",".join([str(i), token, "True", *one, *two, values[9]]))
    path.write_text("\n".join(lines) + "\n")
    return path


def test_two_stage_files_are_read_per_stage_and_expected_differences_pass(
    tmp_path: Path, capsys
) -> None:
    ep_low = [*ONE[:4], "0.85", *ONE[5:], "0.9"]
    ours = _two_stage(tmp_path / "ours.csv", [("a", 1, [*ONE, "1.0"]), ("b", 2, ep_low)])
    theirs = _two_stage(
        tmp_path / "navsim.csv",
        [("a", 1, [*ONE, "1.0"]), ("b", 2, [*ONE, "1.0"]),
         ("extended_pdm_score_combined", 1, [*ONE, "1.0"])],
    )  # fmt: skip
    scores = compare.read_scores(ours)
    assert scores["b"]["ego_progress"] == 0.85 and scores["a"]["ego_progress"] == 1.0
    expected = tmp_path / "leak.txt"
    expected.write_text("b\nc\n")
    compare.main([str(ours), str(theirs), "--expect-differ", str(expected)])
    assert "1 tokens differ; 1 of them expected, 0 not" in capsys.readouterr().out


def test_an_unexpected_difference_fails_the_check(tmp_path: Path, capsys) -> None:
    ours = _two_stage(tmp_path / "ours.csv", [("a", 2, [*ONE[:4], "0.85", *ONE[5:], "0.9"])])
    theirs = _two_stage(tmp_path / "navsim.csv", [("a", 2, [*ONE, "1.0"])])
    expected = tmp_path / "leak.txt"
    expected.write_text("")
    with pytest.raises(SystemExit) as stop:
        compare.main([str(ours), str(theirs), "--expect-differ", str(expected)])
    assert stop.value.code == 1
    assert "unexpected: a" in capsys.readouterr().out


def test_tokens_in_one_file_only_are_named_and_fail_require_all(tmp_path: Path, capsys) -> None:
    ours = _two_stage(tmp_path / "ours.csv", [("a", 1, [*ONE, "1.0"]), ("b", 2, [*ONE, "1.0"])])
    theirs = _two_stage(tmp_path / "navsim.csv", [("a", 1, [*ONE, "1.0"])])
    compare.main([str(ours), str(theirs)])
    assert "1 tokens only in ours: b" in capsys.readouterr().out
    with pytest.raises(SystemExit) as stop:
        compare.main([str(ours), str(theirs), "--require-all"])
    assert stop.value.code == 1
    compare.main([str(ours), str(ours), "--require-all"])  # every token joined: no exit
