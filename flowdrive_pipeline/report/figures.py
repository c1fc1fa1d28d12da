"""A bar chart of EPDMS and its sub-metrics per table row (the PNG beside each table)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from flowdrive_pipeline import atomic  # noqa: E402
from flowdrive_pipeline.report.tables import HEADERS, METRICS, RunScores, TableRow, TableSpec  # noqa: E402


def plot_table(path: Path, spec: TableSpec, rows: list[tuple[TableRow, RunScores | None]]) -> None:
    scored = [(row, s) for row, s in rows if s is not None]
    fig, ax = plt.subplots(figsize=(max(6.0, 1.1 * len(METRICS)), 3.6))
    width = 0.8 / max(1, len(scored))
    x = np.arange(len(METRICS))
    for i, (row, scores) in enumerate(scored):
        values = [100 * np.nan_to_num(scores.means[m]) for m in METRICS]
        ax.bar(x + (i - (len(scored) - 1) / 2) * width, values, width, label=row.label)
    ax.set_xticks(x, [HEADERS[m] for m in METRICS])
    ax.set_ylim(0, 105)
    ax.set_ylabel("score (x100)")
    ax.set_title(f"{spec.title} ({spec.split})", fontsize=10)
    ax.legend(fontsize=7, loc="lower left", ncol=2)
    fig.tight_layout()
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
