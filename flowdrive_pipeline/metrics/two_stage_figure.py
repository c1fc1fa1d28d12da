"""`eval/<split>_weights.png`: where the plan ended against where the follow-ups start.

One panel per stage-1 group (the first `MAX_GROUPS`), in the ego frame of its "now" frame: the
agent's 4 s endpoint (x) and every follow-up's start (o, area and colour by its pseudo-closed-loop
weight, label = its stage-2 EPDMS), so a reader sees which follow-ups a plan is judged on.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from flowdrive_pipeline import atomic  # noqa: E402
from flowdrive_pipeline.metrics.two_stage import GroupScore  # noqa: E402

MAX_GROUPS = 6


def _local(points: np.ndarray, origin: np.ndarray, heading: float) -> np.ndarray:
    """(K, 2) global -> frame at origin (2,) with heading (x forward)."""
    c, s = np.cos(heading), np.sin(heading)
    d = points - origin[None]
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], 1)


def plot_weights(path: Path, groups: list[GroupScore], label: str) -> None:
    shown = groups[:MAX_GROUPS]
    if not shown:
        return
    fig, axes = plt.subplots(1, len(shown), figsize=(3.2 * len(shown), 3.4), squeeze=False)
    for ax, g in zip(axes[0], shown, strict=False):
        starts = np.stack([r.start for r in g.syn_now])
        centre = starts.mean(0)
        headings = np.array([r.heading for r in g.syn_now])
        headings = headings[np.isfinite(headings)]
        heading = (
            float(np.arctan2(np.sin(headings).mean(), np.cos(headings).mean()))
            if len(headings)
            else 0.0
        )
        local = _local(starts, centre, heading)
        ax.scatter(local[:, 1], local[:, 0], s=30 + 600 * g.weights_now, c=g.weights_now,
                   cmap="viridis", vmin=0, vmax=1, edgecolors="k", linewidths=0.5)  # fmt: skip
        for (x, y), r in zip(local, g.syn_now, strict=True):
            ax.annotate(f"{100 * r.value('epdms'):.0f}", (y, x), fontsize=6, ha="center",
                        va="bottom", xytext=(0, 5), textcoords="offset points")  # fmt: skip
        if np.all(np.isfinite(g.now.endpoint)):
            end = _local(g.now.endpoint[None], centre, heading)[0]
            ax.plot(end[1], end[0], "rx", ms=10, mew=2, label=f"{label} endpoint")
        ax.set_title(f"{g.now.token[:8]}: EPDMS {100 * g.combined['epdms']:.0f}", fontsize=8)
        ax.set_xlabel("lateral (m, left +)", fontsize=7)
        ax.set_ylabel("longitudinal (m)", fontsize=7)
        ax.invert_xaxis()  # left on the left, as seen from the car
        ax.set_aspect("equal", adjustable="datalim")
        ax.tick_params(labelsize=6)
    axes[0][0].legend(fontsize=6, loc="lower left")
    fig.suptitle("follow-up starts (size/colour: weight, label: stage-2 EPDMS) at t = 4 s",
                 fontsize=9)  # fmt: skip
    fig.tight_layout()
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
