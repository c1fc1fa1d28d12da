"""The anchors figure: every anchor drawn in the ego frame (x up, y to the left)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flowdrive_pipeline import atomic


def plot_anchors(anchors: np.ndarray, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 6))
    for i, anchor in enumerate(anchors):  # ego frame drawn with x up and y (left) to the left
        ax.plot(anchor[:, 1], anchor[:, 0], "o-", ms=2.5, lw=1.2, label=str(i) if i < 20 else None)
    ax.plot([0], [0], "k^", ms=8)
    # a square window around the anchors (and the ego), with +y to the left
    x_lo, x_hi = min(0.0, float(anchors[..., 0].min())), float(anchors[..., 0].max())
    half = max(float(np.abs(anchors[..., 1]).max()), (x_hi - x_lo) / 2) + 2.0
    centre = (x_lo + x_hi) / 2
    ax.set_xlim(half, -half)
    ax.set_ylim(centre - half, centre + half)
    ax.set_aspect("equal")
    ax.set_xlabel("y (m, left)")
    ax.set_ylabel("x (m, forward)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)
