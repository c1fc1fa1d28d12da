"""K-Means trajectory anchors from cached GT futures (DiffusionDrive-style, planner_designs §1.2).

The 8 future (x, y) poses of each valid navtrain sample are flattened to 16-D and clustered
with sklearn K-Means (k-means++, fixed seed, several inits); the centres reshaped to (K, 8, 2)
are the anchors. Coverage: for each GT, the distance to its nearest anchor, where distance is
the mean over the 8 poses of the L2 (x, y) error (an ADE), in metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sklearn.cluster import KMeans


@dataclass(frozen=True)
class AnchorFit:
    anchors: np.ndarray  # (K, 8, 2) float32, ego frame
    inertia: float  # K-Means objective: sum of squared 16-D distances to the nearest centre
    nearest_ade: np.ndarray  # (N,) mean-over-poses L2 distance of each GT to its nearest anchor

    @property
    def coverage(self) -> dict[str, float]:
        return {"mean_m": float(self.nearest_ade.mean()),
                "p90_m": float(np.percentile(self.nearest_ade, 90))}


def anchor_distances(futures: np.ndarray, anchors: np.ndarray) -> np.ndarray:
    """(N, K) mean over poses of the L2 distance between futures (N, 8, 2) and anchors (K, 8, 2)."""
    diff = futures[:, None] - anchors[None]  # (N, K, 8, 2)
    return np.linalg.norm(diff, axis=-1).mean(-1)


def fit_anchors(futures: np.ndarray, k: int, seed: int = 0, n_init: int = 10,
                max_iter: int = 300) -> AnchorFit:
    """Cluster futures (N, 8, 2) into `k` anchors. Needs N >= k (the caller checks)."""
    n = len(futures)
    flat = futures.reshape(n, -1).astype(np.float64)  # (N, 16)
    km = KMeans(n_clusters=k, init="k-means++", n_init=n_init, max_iter=max_iter,
                random_state=seed).fit(flat)
    anchors = km.cluster_centers_.reshape(k, *futures.shape[1:]).astype(np.float32)  # (K, 8, 2)
    nearest = anchor_distances(futures.astype(np.float64), anchors.astype(np.float64)).min(1)
    return AnchorFit(anchors, float(km.inertia_), nearest)
