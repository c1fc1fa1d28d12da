"""Per-sub-metric agreement between our per-token EPDMS CSV and navsim's.

    .venv/bin/python benchmarks/compare_navsim.py data/runs/human/eval/navtest.csv navsim.csv
    .venv/bin/python benchmarks/compare_navsim.py ours.csv navsim.csv --tolerance 1e-6 --worst 5

Both files use navsim's one-stage layout (`run_pdm_score_one_stage.py`: `token`, `valid`, the
nine sub-metric columns, `score`; navsim also writes an unnamed index column and a last
`average_all_frames` row, both ignored) or its two-stage one (`run_pdm_score.py`: each column
twice, `<column>_stage_one` filled for stage-1 tokens and `<column>_stage_two` for stage-2
tokens; the three `extended_pdm_score_*` summary rows ignored). Tokens are joined; for every
column the script prints how many joined tokens agree within the tolerance, how many differ by
more than 0.01, the largest difference and both means, then the tokens with the largest EPDMS
difference. Two NaN values (EC without a previous frame) agree. Needs only the standard library.

`--expect-differ FILE` (one token a line) names the tokens allowed to differ, e.g. those whose
navsim PDM-Closed reference depends on the caching order (benchmarks/navsim_reference_order.py,
docs/navsim-deviations.md): the script then exits 1 when a token outside the file differs.
`--require-all` exits 1 when a token is in one file only (a check meant to cover every token).
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

METRICS = (
    "no_at_fault_collisions",
    "drivable_area_compliance",
    "driving_direction_compliance",
    "traffic_light_compliance",
    "ego_progress",
    "time_to_collision_within_bound",
    "lane_keeping",
    "history_comfort",
    "two_frame_extended_comfort",
    "score",
)
SUMMARY_TOKENS = {
    "average_all_frames",
    "extended_pdm_score_stage_one",
    "extended_pdm_score_stage_two",
    "extended_pdm_score_combined",
}


def read_scores(path: Path) -> dict[str, dict[str, float]]:
    """token -> {column: value} of the valid per-token rows of a one-stage CSV."""
    try:
        with path.open(newline="") as handle:
            rows = list(csv.DictReader(handle))
    except OSError as error:
        sys.exit(f"{path}: cannot read ({error.strerror})")
    if not rows or "token" not in rows[0]:
        sys.exit(f"{path}: not a per-token EPDMS CSV (no 'token' column)")
    missing = [m for m in METRICS if not _columns(m, rows[0])]
    if missing:
        sys.exit(f"{path}: missing columns {', '.join(missing)}")
    out = {}
    for row in rows:
        token = row["token"]
        if token in SUMMARY_TOKENS or row.get("valid", "True").strip().lower() == "false":
            continue
        out[token] = {m: _value(row, _columns(m, row)) for m in METRICS}
    return out


def _columns(metric: str, row: dict[str, str]) -> list[str]:
    """The column(s) holding `metric`: its own, else navsim's two-stage pair."""
    if metric in row:
        return [metric]
    pair = [f"{metric}_stage_one", f"{metric}_stage_two"]
    return pair if all(c in row for c in pair) else []


def _value(row: dict[str, str], columns: list[str]) -> float:
    """The first filled of `columns` (a token's own stage in a two-stage file), else NaN."""
    for column in columns:
        if (row[column] or "").strip() not in ("", "nan", "NaN"):
            return float(row[column])
    return math.nan


def _agree(a: float, b: float, tolerance: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return abs(a - b) <= tolerance


def _mean(values: list[float]) -> float:
    finite = [v for v in values if not math.isnan(v)]
    return sum(finite) / len(finite) if finite else math.nan


def agreement_table(
    ours: dict[str, dict[str, float]], theirs: dict[str, dict[str, float]], tolerance: float
) -> list[str]:
    tokens = sorted(set(ours) & set(theirs))
    lines = [
        f"{len(tokens)} joined tokens ({len(ours)} ours, {len(theirs)} navsim); "
        f"agree = |difference| <= {tolerance:g}",
        *unjoined(ours, theirs),
        f"{'metric':32s} {'agree':>9s} {'>0.01':>6s} {'max |d|':>9s} {'ours':>8s} {'navsim':>8s}",
    ]
    for metric in METRICS:
        a = [ours[t][metric] for t in tokens]
        b = [theirs[t][metric] for t in tokens]
        same = sum(_agree(x, y, tolerance) for x, y in zip(a, b, strict=True))
        diffs = [
            abs(x - y) for x, y in zip(a, b, strict=True) if not (math.isnan(x) or math.isnan(y))
        ]
        large = sum(d > 0.01 for d in diffs)
        lines.append(
            f"{metric:32s} {same:4d}/{len(tokens):<4d} {large:6d} {max(diffs, default=0.0):9.1e} "
            f"{_mean(a):8.4f} {_mean(b):8.4f}"
        )
    return lines


def unjoined(ours: dict[str, dict[str, float]], theirs: dict[str, dict[str, float]]) -> list[str]:
    """One line per file holding tokens the other lacks (the first five named)."""
    lines = []
    for name, a, b in (("ours", ours, theirs), ("navsim", theirs, ours)):
        alone = sorted(set(a) - set(b))
        if alone:
            lines.append(f"{len(alone)} tokens only in {name}: {', '.join(alone[:5])}"
                         + (", ..." if len(alone) > 5 else ""))  # fmt: skip
    return lines


def worst_tokens(
    ours: dict[str, dict[str, float]],
    theirs: dict[str, dict[str, float]],
    count: int,
    tolerance: float,
) -> list[str]:
    """The `count` tokens with the largest EPDMS difference beyond the tolerance."""
    tokens = sorted(set(ours) & set(theirs))
    gap = sorted(tokens, key=lambda t: -abs(ours[t]["score"] - theirs[t]["score"]))[:count]
    return [
        f"  {t}: score {ours[t]['score']:.4f} vs {theirs[t]['score']:.4f}, "
        f"EP {ours[t]['ego_progress']:.4f} vs {theirs[t]['ego_progress']:.4f}"
        for t in gap
        if not _agree(ours[t]["score"], theirs[t]["score"], tolerance)
    ]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("ours", type=Path, help="our per-token CSV (evaluate's eval/<split>.csv)")
    parser.add_argument("navsim", type=Path, help="navsim's run_pdm_score(_one_stage) CSV")
    parser.add_argument("--tolerance", type=float, default=1e-6)
    parser.add_argument("--worst", type=int, default=5, help="tokens with the largest gap")
    parser.add_argument("--expect-differ", type=Path, help="tokens allowed to differ (a file)")
    parser.add_argument("--require-all", action="store_true", help="fail on unjoined tokens")
    args = parser.parse_args(argv)
    ours, theirs = read_scores(args.ours), read_scores(args.navsim)
    if not set(ours) & set(theirs):
        sys.exit(f"{args.ours} and {args.navsim} share no token")
    print("\n".join(agreement_table(ours, theirs, args.tolerance)))
    worst = worst_tokens(ours, theirs, args.worst, args.tolerance)
    print("largest EPDMS differences:" if worst else "EPDMS agrees on every joined token")
    if worst:
        print("\n".join(worst))
    if args.expect_differ:
        expected = set(args.expect_differ.read_text().split())
        lines, unexpected = expectation(ours, theirs, expected, args.tolerance)
        print("\n".join(lines))
        if unexpected:
            sys.exit(1)
    if args.require_all and set(ours) != set(theirs):
        sys.exit(1)


def differing_tokens(
    ours: dict[str, dict[str, float]], theirs: dict[str, dict[str, float]], tolerance: float
) -> set[str]:
    """Joined tokens with any column beyond the tolerance."""
    return {
        t for t in set(ours) & set(theirs)
        if not all(_agree(ours[t][m], theirs[t][m], tolerance) for m in METRICS)
    }  # fmt: skip


def expectation(
    ours: dict[str, dict[str, float]],
    theirs: dict[str, dict[str, float]],
    expected: set[str],
    tolerance: float,
) -> tuple[list[str], set[str]]:
    """Report lines on the tokens that differ against those expected to, and the unexpected."""
    differ = differing_tokens(ours, theirs, tolerance)
    unexpected = differ - expected
    agreeing = (expected & set(ours) & set(theirs)) - differ
    lines = [
        f"{len(differ)} tokens differ; {len(differ & expected)} of them expected, "
        f"{len(unexpected)} not; {len(agreeing)} expected tokens agree"
    ]
    lines += [f"  unexpected: {t}" for t in sorted(unexpected)]
    return lines, unexpected


if __name__ == "__main__":
    main()
