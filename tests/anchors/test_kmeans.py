from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest

from flowdrive_pipeline.anchors.kmeans import anchor_distances, fit_anchors
from flowdrive_pipeline.anchors.stage import AnchorsConfig, run_anchors
from flowdrive_pipeline.cache.store import CacheStore
from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.manifest import Manifest, read_manifest
from flowdrive_pipeline.workspace import Workspace

T = np.arange(1, 9) * 0.5  # 0.5 s .. 4 s
MODES = np.stack([np.stack([5 * T, 0 * T], -1),  # straight at 5 m/s
                  np.stack([4 * T, 0.4 * T**2], -1),  # bending left
                  np.stack([4 * T, -0.4 * T**2], -1)])  # bending right -> (3, 8, 2)


def _futures(n_per_mode: int, noise: float = 0.05, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    base = np.repeat(MODES, n_per_mode, axis=0)  # (3n, 8, 2)
    return base + rng.normal(0, noise, base.shape)


def test_anchor_distance_is_mean_l2_over_poses() -> None:
    a = np.zeros((1, 8, 2))
    f = np.zeros((1, 8, 2))
    f[0, :, 0] = 3.0
    f[0, :, 1] = 4.0  # every pose 5 m away
    f[0, 0] = [0.0, 0.0]  # one pose exact -> mean 7 * 5 / 8
    np.testing.assert_allclose(anchor_distances(f, a), [[35 / 8]])


def test_kmeans_recovers_the_modes_and_is_deterministic() -> None:
    futures = _futures(20)
    fit = fit_anchors(futures, k=3, seed=0, n_init=4)
    assert fit.anchors.shape == (3, 8, 2) and fit.anchors.dtype == np.float32
    order = np.argsort(fit.anchors[:, -1, 1])  # right, straight, left by final y
    np.testing.assert_allclose(fit.anchors[order], MODES[[2, 0, 1]], atol=0.05)
    assert fit.coverage["mean_m"] < 0.1 and fit.coverage["p90_m"] < 0.15
    again = fit_anchors(futures, k=3, seed=0, n_init=4)
    np.testing.assert_array_equal(fit.anchors, again.anchors)


def _fake_cache(workspace: Workspace, futures: np.ndarray, valid: np.ndarray) -> None:
    store = CacheStore(workspace.cache_dir("navtrain"))
    store.folder.mkdir(parents=True)
    store.create(len(futures), 8)
    traj = np.zeros((len(futures), 8, 3), np.float32)
    traj[..., :2] = futures
    samples = [{name: np.zeros(shape, dtype) for group in store.schema.values()
                for name, (shape, dtype) in group.items()} | {"trajectory": t} for t in traj]
    store.write_rows(list(range(len(futures))), samples)
    store.write_valid(valid)
    Manifest(stage="cache", params={"split": "navtrain"}).write(store.folder)


def test_run_anchors_writes_the_artifacts_and_skips_when_up_to_date(workspace: Workspace) -> None:
    futures = _futures(4)
    valid = np.ones(len(futures), bool)
    valid[0] = False  # invalid rows are not clustered
    _fake_cache(workspace, futures, valid)
    config = AnchorsConfig(k=3, n_init=2)
    manifest, skipped = run_anchors(config, workspace)
    folder = workspace.anchors_dir(3)
    assert not skipped and manifest.counts == {"samples": 11, "anchors": 3}
    anchors = np.load(folder / "anchors.npy")
    assert anchors.shape == (3, 8, 2) and anchors.dtype == np.float32
    table = pq.read_table(folder / "anchors.parquet")
    assert table.column_names == ["anchor", "pose", "x", "y"] and table.num_rows == 24
    cols = {name: table.column(name).to_numpy() for name in table.column_names}
    (row,) = np.flatnonzero((cols["anchor"] == 2) & (cols["pose"] == 7))
    np.testing.assert_allclose([cols["x"][row], cols["y"][row]], anchors[2, 7])
    assert (folder / "anchors.png").stat().st_size > 1000
    written = read_manifest(folder)
    assert written is not None and written.extra["split"] == "navtrain"
    assert set(written.extra["coverage"]) == {"mean_m", "p90_m"} and written.extra["inertia"] > 0
    assert run_anchors(config, workspace)[1]


def test_any_positive_k_and_too_few_samples(workspace: Workspace) -> None:
    _fake_cache(workspace, _futures(2), np.ones(6, bool))
    manifest, _ = run_anchors(AnchorsConfig(k=1, n_init=1), workspace)
    np.testing.assert_allclose(np.load(workspace.anchors_dir(1) / "anchors.npy")[0],
                               _futures(2).mean(0), atol=1e-5)
    with pytest.raises(DataError, match="6 valid samples .* fewer than k=7"):
        run_anchors(AnchorsConfig(k=7), workspace)
