"""`flowdrive anchors --k 20`: K-Means anchors of the cached navtrain GT futures.

    flowdrive anchors --k 20
    -> data/anchors/k20/anchors.parquet (anchor, pose, x, y), anchors.npy (20, 8, 2) float32,
       manifest.json (split, seed, samples, inertia, coverage), anchors.png
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import pyarrow as pa
import typer

from flowdrive_pipeline import atomic
from flowdrive_pipeline.anchors.kmeans import AnchorFit, fit_anchors
from flowdrive_pipeline.cache.store import CacheStore, require_cache
from flowdrive_pipeline.cli_common import WorkspaceOption
from flowdrive_pipeline.config import as_params, check_numbers, load_stage_config
from flowdrive_pipeline.errors import ConfigError, DataError
from flowdrive_pipeline.manifest import Manifest, is_up_to_date
from flowdrive_pipeline.workspace import Workspace

BUILDER_VERSION = "anchors-1"


@dataclass
class AnchorsConfig:
    k: int = 20  # number of anchors
    split: str = "navtrain"  # cached split whose GT futures are clustered
    seed: int = 0  # K-Means random_state
    n_init: int = 10  # K-Means restarts (best inertia kept)
    max_iter: int = 300

    def validate(self) -> None:
        check_numbers(self, "anchors", non_negative=("seed",))
        if self.k < 1 or self.n_init < 1 or self.max_iter < 1:
            raise ConfigError("anchors: k, n_init and max_iter must be >= 1")


def gt_futures(workspace: Workspace, split: str) -> np.ndarray:
    """(N, 8, 2) x, y of the GT trajectory of every valid cached sample."""
    store = CacheStore(workspace.cache_dir(split))
    rows = np.flatnonzero(store.valid())
    trajectory = np.asarray(store.arrays()["trajectory"][:])  # (N_all, 8, 3)
    return trajectory[rows, :, :2]


def anchors_table(anchors: np.ndarray) -> pa.Table:
    k, poses, _ = anchors.shape
    return pa.table({
        "anchor": pa.array(np.repeat(np.arange(k), poses), pa.int32()),
        "pose": pa.array(np.tile(np.arange(poses), k), pa.int32()),
        "x": pa.array(anchors[..., 0].ravel(), pa.float32()),
        "y": pa.array(anchors[..., 1].ravel(), pa.float32()),
    })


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


def run_anchors(config: AnchorsConfig, workspace: Workspace) -> tuple[Manifest, bool]:
    """Fit and write the anchors; returns (manifest, skipped)."""
    folder = workspace.anchors_dir(config.k)
    cache_folder = workspace.cache_dir(config.split)
    expected = Manifest(stage="anchors", params=as_params(config),
                        inputs={"cache": require_cache(workspace, config.split)},
                        builder_version=BUILDER_VERSION)
    if is_up_to_date(folder, expected):
        return expected, True
    futures = gt_futures(workspace, config.split)
    if len(futures) < config.k:
        raise DataError(cache_folder, f"{len(futures)} valid samples in {config.split} are fewer "
                        f"than k={config.k} anchors; cache more scenes or lower --k")
    fit: AnchorFit = fit_anchors(futures, config.k, config.seed, config.n_init, config.max_iter)
    folder.mkdir(parents=True, exist_ok=True)
    with atomic.atomic_path(folder / "anchors.npy") as tmp, open(tmp, "wb") as f:
        np.save(f, fit.anchors)
    atomic.write_parquet(folder / "anchors.parquet", anchors_table(fit.anchors))
    plot_anchors(fit.anchors, folder / "anchors.png",
                 f"{config.k} K-Means anchors, {config.split} ({len(futures)} GT)")
    expected.counts = {"samples": len(futures), "anchors": config.k}
    expected.extra = {
        "split": config.split, "seed": config.seed, "inertia": fit.inertia,
        "coverage": fit.coverage,
        "coverage_distance": "per GT: min over anchors of the mean over the 8 poses of the "
                             "L2 (x, y) distance, metres",
        "features": "8 future (x, y) poses in the ego frame flattened to 16-D",
    }
    expected.write(folder)
    return expected, False


def anchors(
    k: Annotated[int | None, typer.Option("--k", help="Number of anchors.")] = None,
    split: Annotated[str | None, typer.Option(help="Cached split to cluster.")] = None,
    seed: Annotated[int | None, typer.Option(help="K-Means seed.")] = None,
    workspace: WorkspaceOption = Workspace.at().root,
) -> None:
    """K-Means anchors (K, 8, 2) of the cached GT futures."""
    config = load_stage_config(AnchorsConfig, "anchors", {"k": k, "split": split, "seed": seed})
    ws = Workspace.at(workspace)
    manifest, skipped = run_anchors(config, ws)
    folder = ws.anchors_dir(config.k)
    if skipped:
        typer.echo(f"anchors k={config.k}: up to date ({folder})")
        return
    cov = manifest.extra["coverage"]
    typer.echo(f"anchors k={config.k}: {manifest.counts['samples']} GT, inertia "
               f"{manifest.extra['inertia']:.1f}, coverage mean {cov['mean_m']:.2f} m, "
               f"p90 {cov['p90_m']:.2f} m -> {folder}")
