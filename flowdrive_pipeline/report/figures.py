"""Report figures: sub-metric bars by method (with CIs) and EPDMS against the sweep's σ."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import matplotlib.ticker

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from flowdrive_pipeline import atomic  # noqa: E402
from flowdrive_pipeline.report.stats import METRICS  # noqa: E402
from flowdrive_pipeline.report.tables import HEADERS, RowResult, TableSpec  # noqa: E402


def _save(fig: plt.Figure, path: Path) -> None:
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png", bbox_inches="tight")
    plt.close(fig)


def y_floor(lows: list[float]) -> float:
    """Start the axis a little below the lowest interval, so 1-2 point gaps stay visible."""
    lowest = min(lows, default=0.0)
    return 0.0 if lowest < 30 else float(np.floor((lowest - 5) / 10) * 10)


def plot_metric_bars(path: Path, spec: TableSpec, results: list[RowResult]) -> None:
    """Grouped bars: one group per sub-metric, one bar per method, 95 % CI as error bars."""
    scored = [r for r in results if r.available]
    fig, ax = plt.subplots(figsize=(max(7.0, 1.2 * len(METRICS)), 4.0))
    width = 0.8 / max(1, len(scored))
    x = np.arange(len(METRICS))
    lows = []
    for i, r in enumerate(scored):
        means = np.array([100 * r.estimates[m].mean for m in METRICS])
        low = np.array([100 * r.estimates[m].low for m in METRICS])
        high = np.array([100 * r.estimates[m].high for m in METRICS])
        lows += [v for v in low if np.isfinite(v)]
        err = np.nan_to_num(np.stack([means - low, high - means]))
        ax.bar(x + (i - (len(scored) - 1) / 2) * width, np.nan_to_num(means), width,
               yerr=err, capsize=2, label=r.row.label, error_kw={"elinewidth": 0.8})
    ax.set_xticks(x, [HEADERS[m] for m in METRICS])
    ax.set_ylim(y_floor(lows), 101)
    ax.set_ylabel("score (x100), 95 % CI")
    ax.set_title(f"{spec.title} ({spec.split})", fontsize=10)
    ax.grid(axis="y", alpha=0.3)
    # below the axes: never over the bars
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.1),
              ncol=min(4, max(1, len(scored))), frameon=False)  # fmt: skip
    _save(fig, path)


def plot_sweep(path: Path, results: list[RowResult], points: list[dict[str, float]]) -> None:
    """EPDMS against σ with 95 % CI error bars, one line per setting of the other parameters."""
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    groups: dict[tuple, list[tuple[float, RowResult]]] = {}
    for point, r in zip(points, results, strict=True):
        key = tuple((k, v) for k, v in point.items() if k != "sigma")
        groups.setdefault(key, []).append((point["sigma"], r))
    for key, members in groups.items():
        members = sorted((s, r) for s, r in members if r.available)
        if not members:
            continue
        sigma = [s for s, _ in members]
        mean = np.array([100 * r.estimates["epdms"].mean for _, r in members])
        low = np.array([100 * r.estimates["epdms"].low for _, r in members])
        high = np.array([100 * r.estimates["epdms"].high for _, r in members])
        label = ", ".join(f"{k}={v:g}" for k, v in key)
        line = ax.errorbar(sigma, mean, yerr=[mean - low, high - mean], marker="o", capsize=3,
                           label=f"{label} (mean of seeds, 95 % CI)")  # fmt: skip
        for s, r in members:  # each seed alone: the spread the scene CI does not include
            seeds = 100 * np.asarray(r.per_seed["epdms"])
            ax.scatter([s] * len(seeds), seeds, s=12, marker="x",
                       color=line[0].get_color(), alpha=0.7)  # fmt: skip
    ax.set_xscale("log")
    ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
    ax.set_xticks(sorted({p["sigma"] for p in points}),
                  [f"{s:g}" for s in sorted({p["sigma"] for p in points})])  # fmt: skip
    ax.set_xlabel("σ (eq. 2); x: single seeds")
    ax.set_ylabel("EPDMS (x100), 95 % CI")
    ax.set_title("EPDMS against the risk-field spread σ", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.18), frameon=False)
    _save(fig, path)
