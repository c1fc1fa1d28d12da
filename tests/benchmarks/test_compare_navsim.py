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
