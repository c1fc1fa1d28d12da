"""Frame-to-frame consistency of the selected plans of runs (what EC measures), beside the human.

Per run, on the split's predictions and evaluation:
  jerk      mean |third difference| of the selected plan's xy (origin + 8 poses at 0.5 s), m/s^3
  switch    fraction of adjacent-frame pairs (token, previous token) whose selected mode differs
  ec_switch mean EC of the pairs that switch mode, ec_keep of those that keep it
  acc ... yaw_acc  share of pairs whose EC fails on that term (pdm.comfort.EC_TERMS: the RMS
            of the difference of the simulated states over the 3.5 s both frames plan, above
            0.7 m/s^2, 0.5 m/s^3, 0.1 rad/s, 0.1 rad/s^2); a pair can fail several
  noise     with --seeds-of RUN S1 S2: fraction of tokens whose selected mode differs between
            inference seeds S1 and S2 (predict --seed) and the p90 of the selected plans' mean
            displacement, m (inference-noise sensitivity)
The first row is the human (cached GT futures) as the baseline, measured in the same run.

.venv/bin/python benchmarks/plan_consistency.py --runs tiny-s0 tiny-diffusiondrive-s0
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from flowdrive_pipeline.cache.store import CacheStore
from flowdrive_pipeline.metric_cache.cache import MetricCacheStore
from flowdrive_pipeline.metrics.epdms import score_scenes
from flowdrive_pipeline.pdm.comfort import EC_LIMITS, extended_comfort_terms
from flowdrive_pipeline.predictions import read_predictions

DT = 0.5


def mean_jerk(xy: np.ndarray) -> float:
    """xy (N, 8, 2) -> mean |jerk| over the plans, origin prepended (the ego now)."""
    path = np.concatenate([np.zeros_like(xy[:, :1]), xy], axis=1)  # (N, 9, 2)
    jerk = np.diff(path, n=3, axis=1) / DT**3  # (N, 6, 2)
    return float(np.linalg.norm(jerk, axis=-1).mean())


def selected_plans(path: Path) -> dict[str, tuple[int, np.ndarray]]:
    """token -> (selected mode, (8, 3) poses)."""
    pred = read_predictions(path)
    return {str(t): (int(m), p) for t, m, p, s in
            zip(pred.token, pred.mode, pred.poses, pred.selected, strict=True) if s}


def ec_term_failures(metric_dir: Path, poses: dict[str, np.ndarray],
                     previous: dict[str, str]) -> np.ndarray:  # fmt: skip
    """(4,) share of the (token, previous token) pairs, both planned, failing each EC term."""
    pairs = [(t, previous[t]) for t in poses if previous.get(t) in poses]
    tokens = sorted({t for pair in pairs for t in pair})
    caches = MetricCacheStore(metric_dir).load_many(tokens)
    scores = score_scenes([caches[t] for t in tokens], [poses[t][None] for t in tokens])
    states = {t: s.states[0] for t, s in zip(tokens, scores, strict=True)}  # (41, 11) each
    current = np.stack([states[t] for t, _ in pairs])  # (P, 41, 11)
    before = np.stack([states[p] for _, p in pairs])
    return (extended_comfort_terms(current, before) > EC_LIMITS).mean(0)


def _terms(fails: np.ndarray) -> str:
    return " ".join(f"{f:7.2f}" for f in fails)


def run_row(ws: Path, run: str, split: str, previous: dict[str, str]) -> str:
    plans = selected_plans(ws / "runs" / run / "predictions" / f"{split}.parquet")
    table = pq.read_table(ws / "runs" / run / "eval" / f"{split}.parquet").to_pydict()
    ec = dict(zip(table["token"], table["ec"], strict=True))
    switch, keep = [], []
    for token, (mode, _) in plans.items():
        prev = previous.get(token)
        if prev in plans and ec.get(token) is not None and not np.isnan(ec[token]):
            (switch if plans[prev][0] != mode else keep).append(ec[token])
    n = len(switch) + len(keep)
    jerk = mean_jerk(np.stack([p[:, :2] for _, p in plans.values()]))
    fails = ec_term_failures(ws / "cache" / split / "metric",
                             {t: p.astype(np.float64) for t, (_, p) in plans.items()}, previous)
    return (f"{run:28s} {jerk:6.2f} {len(switch) / max(n, 1):7.2f} "
            f"{np.mean(switch) if switch else float('nan'):9.2f} "
            f"{np.mean(keep) if keep else float('nan'):8.2f} {_terms(fails)}  ({n} pairs)")


def seed_noise(ws: Path, run: str, split: str, seeds: list[str]) -> str:
    a, b = (selected_plans(ws / "runs" / run / "predictions" / f"{split}-seed{s}.parquet")
            for s in seeds)
    tokens = sorted(set(a) & set(b))
    changed = np.mean([a[t][0] != b[t][0] for t in tokens])
    moved = [np.linalg.norm(a[t][1][:, :2] - b[t][1][:, :2], axis=-1).mean() for t in tokens]
    return (f"{run}: inference seeds {seeds[0]} vs {seeds[1]}: selected mode differs on "
            f"{changed:.1%} of {len(tokens)} tokens, plan displacement p90 "
            f"{np.percentile(moved, 90):.3f} m, max {np.max(moved):.3f} m")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", nargs="+", default=[])
    parser.add_argument("--split", default="navtest")
    parser.add_argument("--workspace", type=Path, default=Path("data"))
    parser.add_argument("--seeds-of", nargs=3, metavar=("RUN", "S1", "S2"),
                        help="compare predictions/<split>-seed<S>.parquet of RUN")
    args = parser.parse_args()
    ws = args.workspace
    scenes = pq.read_table(ws / "cache" / args.split / "scenes.parquet").to_pydict()
    previous = dict(zip(scenes["token"], scenes["previous_token"], strict=True))
    gt = CacheStore(ws / "cache" / args.split).arrays()["trajectory"][:]  # (N, 8, 3)
    gt_plans = dict(zip(scenes["token"], gt.astype(np.float64), strict=True))
    human = ec_term_failures(ws / "cache" / args.split / "metric", gt_plans, previous)
    print(f"{'run':28s} {'jerk':>6s} {'switch':>7s} {'ec_switch':>9s} {'ec_keep':>8s} "
          f"{'acc':>7s} {'jerk':>7s} {'yaw_rate':>7s} {'yaw_acc':>7s}")
    print(f"{'human (GT futures)':28s} {mean_jerk(gt[..., :2]):6.2f} {'':7s} {'':9s} {'':8s} "
          f"{_terms(human)}")
    for run in args.runs:
        print(run_row(ws, run, args.split, previous))
    if args.seeds_of:
        print(seed_noise(ws, args.seeds_of[0], args.split, list(args.seeds_of[1:])))


if __name__ == "__main__":
    main()
