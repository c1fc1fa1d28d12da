from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from flowdrive_pipeline.report.compare import main as compare_main
from flowdrive_pipeline.report.stage import sweep_spec, write_table
from flowdrive_pipeline.report.stats import METRICS
from flowdrive_pipeline.report.tables import TableRow, TableSpec, collect
from flowdrive_pipeline.workspace import Workspace


def write_eval(path: Path, epdms: list[float], valid: list[bool], ec: list[float]) -> None:
    n = len(epdms)
    columns = {"token": [f"t{i:03d}" for i in range(n)], "valid": valid, "reason": [""] * n}
    for metric in METRICS:
        columns[metric] = np.ones(n)
    columns["epdms"] = np.array(epdms)
    columns["ec"] = np.array(ec)
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.table(columns), path)


def evaluated(ws: Workspace, run: str, epdms: np.ndarray) -> None:
    n = len(epdms)
    write_eval(ws.run_dir(run) / "eval" / "navtest.parquet", list(epdms), [True] * n, [1.0] * n)


SPEC = TableSpec(
    "ablation", "Ablation", "navtest",
    (TableRow("full", "all on"), TableRow("off", "all off"), TableRow("gone", "not run"),
     TableRow("human", "Human", agent=True, oracle=True)),
    reference="full",
)  # fmt: skip


def test_cells_average_seeds_and_rows_compare_paired_with_the_reference(tmp_path: Path) -> None:
    ws = Workspace.at(tmp_path)
    base = np.random.default_rng(0).uniform(0.5, 0.9, 60)
    evaluated(ws, "full-s0", base + 0.04)
    evaluated(ws, "full-s1", base + 0.06)
    evaluated(ws, "off-s0", base)
    evaluated(ws, "off-s1", base)
    evaluated(ws, "human", np.ones(60))
    results = collect(SPEC, ws, [0, 1])
    full, off, gone, human = results
    assert np.isclose(full.estimates["epdms"].mean, base.mean() + 0.05)
    assert full.per_seed["epdms"] == [
        float(np.mean(base + 0.04)),
        float(np.mean(base + 0.06)),
    ]
    assert np.isclose(off.difference["epdms"].mean, -0.05)  # off - full, every scene
    assert np.isclose(off.difference["epdms"].high, -0.05) and not off.difference["epdms"].noise
    assert gone.missing == ["gone-s0", "gone-s1"] and not gone.available
    assert human.runs == ["human"]  # an agent has no seeds

    markdown = write_table(SPEC, ws, ws.report_dir("r"), [0, 1])
    assert "| all off |" in markdown and "-5.0 [-5.0, -5.0]" in markdown
    assert "not run: missing gone-s0, gone-s1" in markdown
    assert "<!-- seeds: 0 1 -->" in markdown and "<!-- world:" in markdown
    assert "**" in markdown.split("| all on |")[1].split("\n")[0]  # best EPDMS row is bold
    tex = (ws.report_dir("r") / "ablation.tex").read_text()
    assert r"\toprule" in tex and r"\textbf{" in tex and r"\underline{" in tex
    assert "% runs: full-s0 full-s1 off-s0 off-s1 gone-s0 gone-s1 human" in tex
    csv = (ws.report_dir("r") / "ablation.csv").read_text().splitlines()
    assert csv[0].startswith("# commit: ") and any(line.startswith("all off,") for line in csv)
    assert (ws.report_dir("r") / "ablation.png").stat().st_size > 1000


def test_compare_labels_noise_and_resolves_seeds_and_globs(tmp_path: Path) -> None:
    ws = Workspace.at(tmp_path)
    rng = np.random.default_rng(1)
    base = rng.uniform(0.4, 0.9, 80)
    evaluated(ws, "a-s0", base + 0.03)
    evaluated(ws, "a-s1", base + 0.03)
    evaluated(ws, "b-s0", base)
    evaluated(ws, "b-s1", base)
    evaluated(ws, "c-s0", rng.permutation(base))
    text = compare_main(ws, "a", "b", "navtest", [0, 1])
    assert "A = a-s0,a-s1 (2 seed(s)), B = b-s0,b-s1" in text
    epdms = next(line for line in text.splitlines() if line.startswith("EPDMS"))
    assert "+3.00" in epdms and "A better" in epdms
    text = compare_main(ws, "b-s[0-9]", "c-s0", "navtest", None)
    assert "B = c-s0 (1 seed(s))" in text and "b-s0,b-s1 (2 seed(s))" in text
    epdms = next(line for line in text.splitlines() if line.startswith("EPDMS"))
    assert epdms.endswith("noise")


def test_sweep_table_rows_come_from_the_sweep_manifest(tmp_path: Path) -> None:
    ws = Workspace.at(tmp_path)
    points = [
        {"label": f"s{s}", "run": f"sw-s{s}", "runs": [f"sw-s{s}-s0"],
         "params": {"sigma": float(s), "eta": 1.0, "k_lat": 1.0, "k_lon": 10.0}}
        for s in (20, 10)
    ]  # fmt: skip
    path = ws.root / "sweeps" / "sw" / "sweep.json"
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps({"points": points}))
    spec, params = sweep_spec(TableSpec("sweep", "Sweep", "navtest", ()), ws, "sw")
    assert spec.reference == "sw-s10"  # the paper's best point, not the first
    assert [r.extra["σ"] for r in spec.rows] == ["20", "10"] and params[0]["sigma"] == 20.0
    for s in (10, 20):
        evaluated(ws, f"sw-s{s}-s0", np.linspace(0.5, 0.9, 30) - s / 1000)
    write_table(spec, ws, ws.report_dir("sw"), [0], params)
    assert (ws.report_dir("sw") / "sweep_sigma.png").stat().st_size > 1000


def test_scenario_breakdown_groups_by_tag_and_says_when_there_are_none(tmp_path: Path) -> None:
    ws = Workspace.at(tmp_path)
    evaluated(ws, "a-s0", np.array([1.0, 0.5, 0.0, 0.25]))
    spec = TableSpec("scenarios", "By tag", "navtest", (TableRow("a", "A"), TableRow("b", "B")))
    text = write_table(spec, ws, ws.report_dir("r"), [0])
    assert "No scenario tags" in text and "scenarios.parquet does not exist" in text
    ws.raw.mkdir(parents=True)
    tags = pa.table({"token": ["t000", "t001", "t002", "t003"],
                     "tags": [["cut_in"], ["cut_in", "turn"], ["cruise"], []]})  # fmt: skip
    pq.write_table(tags, ws.raw / "scenarios.parquet")
    text = write_table(spec, ws, ws.report_dir("r"), [0])
    assert "| cut_in | 2 | 75.0 [50.0, 100.0] | missing |" in text
    assert "| cruise | 1 | 0.0 [0.0, 0.0] | missing |" in text
    assert (ws.report_dir("r") / "scenarios.csv").read_text().count("\n") > 3
