"""EPDMS per scenario tag (raw/scenarios.parquet: token, tags list[str]; DESIGN.md contracts).

One line per tag, one column per method: the seed-averaged per-token EPDMS of the tagged scenes
with its bootstrap 95 % CI. A world without tags says so instead of printing an empty table.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.report.stats import Estimate, mean_ci, seed_average
from flowdrive_pipeline.report.tables import RowResult, TableSpec
from flowdrive_pipeline.workspace import Workspace


def scenario_tags(ws: Workspace) -> dict[str, list[str]] | None:
    """tag -> tokens, or None when the world has no raw/scenarios.parquet."""
    path = ws.raw / "scenarios.parquet"
    if not path.exists():
        return None
    table = pq.read_table(path)
    if not {"token", "tags"} <= set(table.column_names):
        raise DataError(path, "needs columns token (string) and tags (list of strings)")
    by_tag: dict[str, list[str]] = {}
    for token, tags in zip(table.column("token").to_pylist(), table.column("tags").to_pylist(),
                           strict=True):  # fmt: skip
        for tag in tags or []:
            by_tag.setdefault(tag, []).append(str(token))
    return dict(sorted(by_tag.items()))


def breakdown(results: list[RowResult], tags: dict[str, list[str]]) -> dict[str, list[Estimate]]:
    """tag -> one EPDMS estimate per row (NaN estimate for a missing run)."""
    averaged = [seed_average(r.scores) if r.available else None for r in results]
    out = {}
    for tag, tokens in tags.items():
        wanted = np.asarray(tokens, dtype=str)
        cells = []
        for scores in averaged:
            if scores is None:
                cells.append(Estimate(float("nan"), float("nan"), float("nan"), 0))
                continue
            mask = np.isin(scores.tokens, wanted)
            cells.append(mean_ci(scores.values["epdms"][mask]))
        out[tag] = cells
    return out


def _cell(e: Estimate) -> str:
    if e.mean != e.mean:
        return "missing" if e.n == 0 else "n/a"
    return f"{100 * e.mean:.1f} [{100 * e.low:.1f}, {100 * e.high:.1f}]"


def write_scenarios(out_dir: Path, spec: TableSpec, results: list[RowResult], ws: Workspace,
                    prov: dict[str, str]) -> str:  # fmt: skip
    """scenarios.md / .csv / .tex; returns the markdown."""
    from flowdrive_pipeline import atomic

    tags = scenario_tags(ws)
    head = [f"**{spec.title}** (split `{spec.split}`)", "",
            *(f"<!-- {k}: {v} -->" for k, v in prov.items())]  # fmt: skip
    if tags is None:
        text = "\n".join([*head, f"No scenario tags: {ws.raw / 'scenarios.parquet'} does not "
                          "exist in this world (written by `flowdrive synth`).", ""])
        for suffix in ("md", "csv", "tex"):
            atomic.write_text(out_dir / f"{spec.name}.{suffix}", text)
        return text
    # tags are world-wide; keep the scenes of this split (those any row scored)
    scored = set().union(*(set(s.tokens.tolist()) for r in results for s in r.scores))
    tags = {tag: kept for tag, tokens in tags.items()
            if (kept := [t for t in tokens if t in scored])}  # fmt: skip
    table = breakdown(results, tags)
    labels = [r.row.label for r in results]
    md = [*head, f"EPDMS x100 per scenario tag, bootstrap 95 % CI over the tagged scenes of "
          f"split `{spec.split}` (a scene may carry several tags); seeds {prov['seeds']}.", "",
          "| Tag | scenes | " + " | ".join(labels) + " |",
          "|" + "---|" * (len(labels) + 2)]  # fmt: skip
    md += [f"| {tag} | {len(tags[tag])} | " + " | ".join(_cell(e) for e in cells) + " |"
           for tag, cells in table.items()]  # fmt: skip
    buffer = io.StringIO()
    buffer.write("".join(f"# {k}: {v}\n" for k, v in prov.items()))
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(["tag", "scenes",
                     *(f"{lab}{s}" for lab in labels for s in ("", "_low", "_high"))])
    for tag, cells in table.items():
        writer.writerow([tag, len(tags[tag]), *(f"{v:.6f}" for e in cells
                                                for v in (e.mean, e.low, e.high))])  # fmt: skip
    esc = [lab.replace("_", r"\_") for lab in labels]
    tex = [*(f"% {k}: {v}" for k, v in prov.items()),
           r"\begin{tabular}{l" + "c" * (len(labels) + 1) + "}", r"\toprule",
           " & ".join(["Tag", "scenes", *esc]) + r" \\", r"\midrule",
           *(" & ".join([tag.replace("_", r"\_"), str(len(tags[tag])),
                         *(_cell(e) for e in cells)]) + r" \\" for tag, cells in table.items()),
           r"\bottomrule", r"\end{tabular}", ""]  # fmt: skip
    markdown = "\n".join(md) + "\n"
    atomic.write_text(out_dir / f"{spec.name}.md", markdown)
    atomic.write_text(out_dir / f"{spec.name}.csv", buffer.getvalue())
    atomic.write_text(out_dir / f"{spec.name}.tex", "\n".join(tex))
    return markdown
