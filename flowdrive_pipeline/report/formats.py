"""A collected table as markdown, LaTeX (booktabs; best bold, second underlined) and CSV.

Every output starts with its provenance (commit, world fingerprint, split, seeds, runs) and
ends by naming the runs that were asked for and not found.
"""

from __future__ import annotations

import csv
import io

from flowdrive_pipeline.report.stats import METRICS, Estimate, seeds_agree
from flowdrive_pipeline.report.tables import HEADERS, RowResult, TableSpec, ranks


def _value(e: Estimate) -> str:
    return "n/a" if e.mean != e.mean else f"{100 * e.mean:.1f}"


def _interval(e: Estimate) -> str:
    return "" if e.mean != e.mean else f"[{100 * e.low:.1f}, {100 * e.high:.1f}]"


def _delta(e: Estimate | None, seeds: list[float] | None = None) -> str:
    if e is None or e.mean != e.mean:
        return ""
    text = f"{100 * e.mean:+.1f} [{100 * e.low:+.1f}, {100 * e.high:+.1f}]"
    if e.noise:
        return text + " (noise)"
    return text + ("" if seeds_agree(seeds or []) else " (seeds disagree)")


def _delta_cell(r: RowResult, ref: str) -> str:
    if r.row.run == ref:
        return "reference" if r.available else "reference (missing)"
    if not r.difference:
        return "-" if not r.available else f"n/a: reference {ref} missing"
    return _delta(r.difference["epdms"], r.seed_differences.get("epdms"))


def _seeds(result: RowResult) -> str:
    return "agent" if result.row.agent else str(len(result.runs))


def missing_lines(results: list[RowResult]) -> list[str]:
    return [f"- {r.row.label}: missing {', '.join(r.missing)}" for r in results if r.missing]


def to_markdown(spec: TableSpec, results: list[RowResult], prov: dict[str, str]) -> str:
    ref = spec.reference
    header = ["Method", *spec.extra_columns, *(HEADERS[m] + " ↑" for m in METRICS),
              "seeds", "EPDMS per seed", "valid",
              *([f"Δ EPDMS vs {ref}"] if ref else [])]  # fmt: skip
    lines = [f"**{spec.title}** (split `{spec.split}`)", "",
             *(f"<!-- {k}: {v} -->" for k, v in prov.items()),
             f"Cells: mean over seeds of the per-token average, x100, with a bootstrap 95 % CI "
             f"over scenes. Commit {prov['commit']}, world {prov['world']}, seeds "
             f"{prov['seeds']}.", "",
             "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]  # fmt: skip
    rank = {m: ranks(results, m) for m in METRICS}
    for i, r in enumerate(results):
        if not r.available:
            cells = ["missing"] * len(METRICS)
        else:
            cells = [_mark_md(f"{_value(r.estimates[m])} {_interval(r.estimates[m])}",
                              rank[m].get(i)) for m in METRICS]  # fmt: skip
        valid = f"{r.estimates['epdms'].n}" if r.available else "-"
        per_seed = " / ".join(f"{100 * v:.1f}" for v in r.per_seed.get("epdms", []))
        row = [r.row.label, *(r.row.extra[c] for c in spec.extra_columns), *cells, _seeds(r),
               per_seed or "-", valid,
               *([_delta_cell(r, ref)] if ref else [])]
        lines.append("| " + " | ".join(row) + " |")
    if ref and any(r.difference for r in results):
        lines += ["", f"Paired per-scene difference to `{ref}` (x100, 95 % CI; noise = CI "
                  "contains 0; seeds disagree = single seeds differ in sign, so the CI over "
                  "scenes understates the uncertainty):", "",
                  "| Method | " + " | ".join(HEADERS[m] for m in METRICS) + " |",
                  "|" + "---|" * (len(METRICS) + 1)]  # fmt: skip
        for r in results:
            if r.difference:
                lines.append(f"| {r.row.label} | "
                             + " | ".join(_delta(r.difference[m], r.seed_differences[m])
                                          for m in METRICS) + " |")  # fmt: skip
    missing = missing_lines(results)
    if missing:
        lines += ["", "Runs not found (not evaluated on this split):", *missing]
    return "\n".join(lines) + "\n"


def _mark_md(text: str, rank: int | None) -> str:
    return f"**{text}**" if rank == 1 else f"<u>{text}</u>" if rank == 2 else text


def _mark_tex(text: str, rank: int | None) -> str:
    return rf"\textbf{{{text}}}" if rank == 1 else rf"\underline{{{text}}}" if rank == 2 else text


def _tex_escape(text: str) -> str:
    return text.replace("_", r"\_").replace("%", r"\%").replace("&", r"\&").replace("#", r"\#")


def to_latex(spec: TableSpec, results: list[RowResult], prov: dict[str, str]) -> str:
    ref = spec.reference
    columns = "l" + "c" * (len(spec.extra_columns) + len(METRICS)) + ("c" if ref else "")
    header = ["Method", *spec.extra_columns, *(HEADERS[m] for m in METRICS),
              *([r"$\Delta$ EPDMS"] if ref else [])]  # fmt: skip
    rank = {m: ranks(results, m) for m in METRICS}
    body = []
    for i, r in enumerate(results):
        cells = (["missing"] * len(METRICS) if not r.available else
                 [_mark_tex(rf"{_value(r.estimates[m])}\tiny{{$\pm${_half(r.estimates[m])}}}",
                            rank[m].get(i)) for m in METRICS])  # fmt: skip
        delta = [_delta(r.difference.get("epdms"), r.seed_differences.get("epdms"))
                 .replace(" (noise)", r"$^\dagger$").replace(" (seeds disagree)", r"$^\ddagger$")
                 or "ref."] if ref else []  # fmt: skip
        body.append(" & ".join([_tex_escape(r.row.label), *(r.row.extra[c] for c in
                                spec.extra_columns), *cells, *delta]) + r" \\")  # fmt: skip
    caption = (f"{_tex_escape(spec.title)}. Mean over seeds ({prov['seeds']}) with the half "
               "width of the bootstrap 95\\% CI over scenes"
               + (r"; $^\dagger$: CI of the difference contains 0; $^\ddagger$: single seeds "
                  "disagree on its sign" if ref else "") + ".")
    return "\n".join([
        *(f"% {k}: {v}" for k, v in prov.items()), *(f"% {m}" for m in missing_lines(results)),
        r"\begin{table}[t]", r"\centering", rf"\caption{{{caption}}}",
        rf"\begin{{tabular}}{{{columns}}}", r"\toprule", " & ".join(header) + r" \\",
        r"\midrule", *body, r"\bottomrule", r"\end{tabular}", r"\end{table}", "",
    ])  # fmt: skip


def _half(e: Estimate) -> str:
    return "" if e.mean != e.mean else f"{100 * (e.high - e.low) / 2:.1f}"


def to_csv(spec: TableSpec, results: list[RowResult], prov: dict[str, str]) -> str:
    """One line per row: mean, low, high per metric (0-1 scale), the difference to the reference."""
    columns = [f"{m}{s}" for m in METRICS for s in ("", "_low", "_high")]
    deltas = [f"d_{m}{s}" for m in METRICS for s in ("", "_low", "_high")]
    header = ["method", "runs", "missing", *spec.extra_columns, *columns, "n_tokens",
              "epdms_per_seed", *deltas]  # fmt: skip
    buffer = io.StringIO()
    buffer.write("".join(f"# {k}: {v}\n" for k, v in prov.items()))
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(header)
    for r in results:
        values = [f"{getattr(r.estimates[m], a):.6f}" if r.available else ""
                  for m in METRICS for a in ("mean", "low", "high")]  # fmt: skip
        diff = [f"{getattr(r.difference[m], a):.6f}" if r.difference else ""
                for m in METRICS for a in ("mean", "low", "high")]  # fmt: skip
        per_seed = " ".join(f"{v:.6f}" for v in r.per_seed.get("epdms", []))
        n = str(r.estimates["epdms"].n) if r.available else ""
        writer.writerow([r.row.label, " ".join(r.runs), " ".join(r.missing),
                         *(r.row.extra[c] for c in spec.extra_columns), *values, n, per_seed,
                         *diff])  # fmt: skip
    return buffer.getvalue()
