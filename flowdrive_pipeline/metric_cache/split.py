"""Build a split's metric cache straight from the raw layout (no sensor features).

`flowdrive cache` builds the metric cache together with the features; this path lets
`flowdrive evaluate --build-metric-cache` (and `flowdrive curate`) score a split whose features
are not needed (or not cacheable, e.g. a world synthesised without cameras). Work item = one
log's scenes, as refs (`navsim.scene_refs`): the worker parses the log itself, so the parent
never holds the split's scenes. The result carries its own manifest
(`cache/<split>/metric/manifest.json`: the split's tokens, log and map files, the PDM-Closed
reference and METRIC_CACHE_VERSION), so a changed world or reference is rebuilt instead of
silently reused.
"""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.manifest import Manifest, is_up_to_date, read_manifest
from flowdrive_pipeline.metric_cache import METRIC_CACHE_VERSION
from flowdrive_pipeline.metric_cache.builder import build_metric_cache
from flowdrive_pipeline.metric_cache.cache import MetricCacheStore
from flowdrive_pipeline.navsim.fingerprint import inputs_fingerprint
from flowdrive_pipeline.navsim.scene_refs import SceneBatch, SceneCut, SceneRef, index_split
from flowdrive_pipeline.navsim.splits import SplitSpec, load_split
from flowdrive_pipeline.parallel import BATCHES_IN_FLIGHT, check_failure_rate, run_items
from flowdrive_pipeline.workspace import Workspace


class BuildLog:
    """Picklable: the scenes of one log -> their MetricCaches (maps loaded once per process).
    A scene that cannot be loaded fails its log's item, as a scene that cannot be cached."""

    def __init__(self, workspace_root: Path, reference: str = "navsim") -> None:
        self.root = Path(workspace_root)
        self.reference = reference

    def __call__(self, batch: SceneBatch) -> list:
        from flowdrive_pipeline.navsim.maps import load_map

        workspace = Workspace.at(self.root)
        caches = []
        for ref, scene, error in batch.load():
            if scene is None:
                raise DataError(ref.source, error or "scene not loaded")
            caches.append(build_metric_cache(scene, load_map(workspace, scene.map_name),
                                             self.reference))
        return caches


def log_batches(spec: SplitSpec, refs: list[SceneRef]) -> list[SceneBatch]:
    """One batch per log (first-appearance order), its scenes in split order: one shard each."""
    by_log: dict[str, list[SceneRef]] = {}
    for ref in refs:
        by_log.setdefault(ref.log_name, []).append(ref)
    cut = SceneCut.of(spec)
    return [SceneBatch(tuple(log_refs), cut) for log_refs in by_log.values()]


def expected_manifest(workspace: Workspace, scenes: Sequence[SceneRef],
                      reference: str) -> Manifest:
    return Manifest(stage="metric-cache", params={"reference": reference},
                    inputs=inputs_fingerprint(workspace, scenes),
                    builder_version=METRIC_CACHE_VERSION)  # fmt: skip


def needs_building(workspace: Workspace, split: str, reference: str = "navsim",
                   run_kwargs: dict[str, Any] | None = None) -> bool:
    """No metric cache yet, or a metric-only one made from other inputs. A metric cache that
    `flowdrive cache` made (no manifest of its own) is that stage's to keep current. The
    split's logs are read for its tokens by `run_kwargs`' workers (default: here, serially)."""
    folder = workspace.metric_cache_dir(split)
    if not MetricCacheStore(folder).tokens():
        return True
    if read_manifest(folder) is None:
        return False
    refs = index_split(workspace, split, run_kwargs={**(run_kwargs or {}), "progress": False})
    return not is_up_to_date(folder, expected_manifest(workspace, refs, reference))


def reusable_metric_cache(workspace: Workspace, split: str, reference: str,
                          run_kwargs: dict[str, Any] | None = None) -> Path | None:
    """The metric-only cache `flowdrive curate` built for a curated split's source (navtrain_all
    for navtrain), when it is current for the same world, reference and METRIC_CACHE_VERSION:
    `flowdrive cache` then copies its scenes' caches instead of building them again. A metric
    cache depends only on the scene's log, its map and the reference, never on the split that
    lists it, so the copy is what a rebuild would give. None for any other split. The source's
    logs are read by `run_kwargs`' workers (`needs_building`)."""
    from flowdrive_pipeline.navsim.splits import load_split

    source = (load_split(split, workspace).curation or {}).get("source")
    if not isinstance(source, str):
        return None
    folder = workspace.metric_cache_dir(source)
    # a metric-only cache (its own manifest), current: no cache that `flowdrive cache` keeps
    if read_manifest(folder) is None or needs_building(workspace, source, reference, run_kwargs):
        return None
    return folder


def build_split_metric_cache(
    workspace: Workspace,
    split: str,
    backend: str = "process",
    workers: int | None = None,
    max_failure_rate: float = 0.1,
    reference: str = "navsim",
) -> int:
    """Write `cache/<split>/metric/` afresh for every scene of the split, then its manifest;
    returns the number cached."""
    spec = load_split(split, workspace)
    run_kwargs = {"backend": backend, "workers": workers, "desc": "metric cache"}
    refs = index_split(workspace, spec, run_kwargs={**run_kwargs, "progress": False})
    folder = workspace.metric_cache_dir(split)
    shutil.rmtree(folder, ignore_errors=True)  # shards of an older world never mix in
    store = MetricCacheStore(folder)
    done, failures = 0, {}
    for outcome in run_items(BuildLog(workspace.root, reference), log_batches(spec, refs),
                             size=len, in_flight_per_worker=BATCHES_IN_FLIGHT, **run_kwargs):
        if outcome.ok:
            store.write_shard(outcome.value)
            done += len(outcome.value)
        else:
            failures.update({ref.token: outcome.error for ref in outcome.item.refs})
    check_failure_rate("metric cache", failures, len(refs), max_failure_rate)
    manifest = expected_manifest(workspace, refs, reference)
    manifest.counts, manifest.failures = {"scenes": done}, failures
    manifest.write(folder)
    return done
