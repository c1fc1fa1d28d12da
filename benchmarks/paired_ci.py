"""Paired difference of two methods on the same split, per sub-metric, with bootstrap 95 % CIs.

A method is one or more runs (seeds) of one preset. For each metric (NC ... EC, EPDMS) it prints
the mean of A and of B (mean over seeds of the per-seed means, with the per-seed values), and the
mean paired per-scene difference A - B with
  ci_scenes  scipy.stats.bootstrap (BCa, 10,000 resamples) over scenes of the per-scene
             difference of the seed-averaged scores (the pairing is by token)
  ci_both    a two-level percentile bootstrap: seeds of A and of B resampled with replacement,
             then scenes, 10,000 times (seed noise included; needs >= 2 seeds to be wider)
EC is defined only for tokens with a previous frame; its difference uses those tokens.

.venv/bin/python benchmarks/paired_ci.py --a tiny-s0 tiny-s1 tiny-s2 \
    --b tiny-diffusiondrive-s0 tiny-diffusiondrive-s1 tiny-diffusiondrive-s2 [--split navtest]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
from scipy.stats import bootstrap

METRICS = ("nc", "dac", "ddc", "tlc", "ep", "ttc", "lk", "hc", "ec", "epdms")
RESAMPLES = 10_000


def scores(workspace: Path, runs: list[str], split: str) -> dict[str, dict[str, float]]:
    """Per run: {token: {metric: value}} of the valid tokens."""
    out = {}
    for run in runs:
        table = pq.read_table(workspace / "runs" / run / "eval" / f"{split}.parquet").to_pydict()
        rows = {}
        for i, token in enumerate(table["token"]):
            if table["valid"][i]:
                rows[token] = {m: float(table[m][i]) for m in METRICS}
        out[run] = rows
    return out


def matrix(per_run: dict, runs: list[str], tokens: list[str], metric: str) -> np.ndarray:
    """(seeds, tokens) scores; NaN where undefined (EC of a first frame)."""
    return np.array([[per_run[r][t][metric] for t in tokens] for r in runs], dtype=float)


def two_level_ci(a: np.ndarray, b: np.ndarray, rng: np.random.Generator) -> tuple[float, float]:
    """Percentile 95 % CI of mean(A) - mean(B), seeds then scenes resampled: a, b (S, T)."""
    n_tok = a.shape[1]
    diffs = np.empty(RESAMPLES)
    for i in range(RESAMPLES):
        sa = rng.integers(0, a.shape[0], a.shape[0])
        sb = rng.integers(0, b.shape[0], b.shape[0])
        tok = rng.integers(0, n_tok, n_tok)
        diffs[i] = a[sa][:, tok].mean() - b[sb][:, tok].mean()
    lo, hi = np.percentile(diffs, [2.5, 97.5])
    return float(lo), float(hi)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--a", nargs="+", required=True, help="runs of method A (seeds)")
    parser.add_argument("--b", nargs="+", required=True, help="runs of method B (seeds)")
    parser.add_argument("--split", default="navtest")
    parser.add_argument("--workspace", type=Path, default=Path("data"))
    args = parser.parse_args()
    per_run = scores(args.workspace, args.a + args.b, args.split)
    tokens = sorted(set.intersection(*(set(v) for v in per_run.values())))
    rng = np.random.default_rng(0)
    print(f"A = {' '.join(args.a)}\nB = {' '.join(args.b)}\n{len(tokens)} paired tokens "
          f"({args.split}); x100; CIs 95 %")
    print(f"{'metric':7s} {'A':>6s} {'B':>6s} {'A-B':>6s} {'ci_scenes':>15s} {'ci_both':>15s}  "
          "per-seed A | per-seed B")
    for metric in METRICS:
        a, b = (matrix(per_run, runs, tokens, metric) for runs in (args.a, args.b))
        keep = ~(np.isnan(a).any(0) | np.isnan(b).any(0))  # tokens where the metric is defined
        a, b = a[:, keep] * 100, b[:, keep] * 100
        d = a.mean(0) - b.mean(0)  # (T,) per-scene difference of the seed means
        if np.ptp(d) > 0:
            res = bootstrap((d,), np.mean, n_resamples=RESAMPLES, method="BCa", random_state=0)
            lo, hi = res.confidence_interval
        else:
            lo = hi = float(d.mean())
        blo, bhi = two_level_ci(a, b, rng)
        seeds_a = " ".join(f"{v:.1f}" for v in a.mean(1))
        seeds_b = " ".join(f"{v:.1f}" for v in b.mean(1))
        print(f"{metric:7s} {a.mean():6.1f} {b.mean():6.1f} {d.mean():+6.2f} "
              f"[{lo:+6.2f},{hi:+6.2f}] [{blo:+6.2f},{bhi:+6.2f}]  {seeds_a} | {seeds_b}")


if __name__ == "__main__":
    main()
