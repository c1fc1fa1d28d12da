"""`--backend ray` on a local Ray instance: the cache, the fields and the scores of a small
generated world (maps and sensors on disk, as on a cluster) equal the process-pool results."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from flowdrive_pipeline.cache.stage import CacheConfig, run_cache
from flowdrive_pipeline.cache.store import CacheStore
from flowdrive_pipeline.fields.stage import FieldsConfig, fields_schema, run_fields
from flowdrive_pipeline.metric_cache.cache import MetricCacheStore
from flowdrive_pipeline.metrics.agents import write_agent_predictions
from flowdrive_pipeline.metrics.stage import EvaluateConfig, score_predictions
from flowdrive_pipeline.storage.rows import RowStore
from flowdrive_pipeline.synth.stage import SynthConfig, run_synth
from flowdrive_pipeline.workspace import Workspace

ray = pytest.importorskip("ray", reason="ray is an optional extra (pip install '.[ray]')")
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def local_ray() -> Iterator[object]:
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def _arrays(store: RowStore) -> dict[str, np.ndarray]:
    return {name: np.asarray(array[:]) for name, array in store.arrays().items()}


def _scores(workspace: Workspace, backend: str, predictions: Path) -> dict[str, np.ndarray]:
    """Constant-velocity agent scored on the cached split: metric -> per-token values."""
    metric_dir = workspace.metric_cache_dir("navtrain")
    store = MetricCacheStore(metric_dir)
    write_agent_predictions("constant-velocity", {t: store.load(t) for t in store.tokens()},
                            predictions)
    rows, failures = score_predictions(metric_dir, predictions,
                                       EvaluateConfig(backend=backend, workers=2))
    assert failures == {} and all(row["valid"] for row in rows)
    return {f"score_{key}": np.array([row[key] for row in rows], np.float64)
            for key in ("nc", "dac", "ep", "ttc", "ec", "epdms")}


def test_ray_backend_equals_the_process_pool(tmp_path: Path, local_ray: object) -> None:
    results = {}
    for backend in ("process", "ray"):
        workspace = Workspace.at(tmp_path / backend)
        run_synth(SynthConfig(logs=1, frames_per_log=18, test_fraction=0.0, width=192,
                              height=108, workers=1), workspace)
        cache = run_cache(CacheConfig(split="navtrain", backend=backend, workers=2), workspace,
                          progress=False)
        assert cache.manifest.counts["failed"] == 0 and cache.computed > 0
        fields_config = FieldsConfig(split="navtrain", backend=backend, workers=2)
        fields = run_fields(fields_config, workspace, progress=False)
        cache_store = CacheStore(workspace.cache_dir("navtrain"))
        fields_store = RowStore(workspace.fields_dir(fields.param_id), fields_schema(fields_config))
        results[backend] = {**_arrays(cache_store), **_arrays(fields_store)}
        results[backend]["tokens"] = np.array(cache_store.tokens())
        assert cache_store.valid().all()
        results[backend].update(_scores(workspace, backend, tmp_path / f"{backend}-cv.parquet"))
    for name, value in results["process"].items():
        np.testing.assert_array_equal(results["ray"][name], value, err_msg=name)
