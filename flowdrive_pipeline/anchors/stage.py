"""The anchors stage: K-Means anchors (K, 8, 2) of a cached split's GT futures.

    manifest, skipped = run_anchors(AnchorsConfig(k=20), Workspace.at("data"))
    -> data/anchors/k20/anchors.parquet (anchor, pose, x, y), anchors.npy (20, 8, 2) float32,
       manifest.json (split, seed, samples, inertia, coverage), anchors.png
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from flowdrive_pipeline import atomic
from flowdrive_pipeline.anchors.figure import plot_anchors
from flowdrive_pipeline.anchors.kmeans import AnchorFit, fit_anchors
from flowdrive_pipeline.cache.store import CacheStore, require_cache
from flowdrive_pipeline.config import as_params, check_numbers
from flowdrive_pipeline.errors import ConfigError, DataError
from flowdrive_pipeline.manifest import Manifest, is_up_to_date
from flowdrive_pipeline.workspace import Workspace

BUILDER_VERSION = "anchors-1"


@dataclass
class AnchorsConfig:
    """Defaults: stages/anchors.toml [params]."""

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
