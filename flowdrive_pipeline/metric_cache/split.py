"""Build a split's metric cache straight from the raw layout (no sensor features).

`flowdrive cache` builds the metric cache together with the features; this path lets
`flowdrive evaluate --build-metric-cache` score a split whose features are not needed (or not
cacheable, e.g. a world synthesised without cameras). Work item = one log's scenes.
"""

from __future__ import annotations

from pathlib import Path

from flowdrive_pipeline.metric_cache.builder import build_metric_cache
from flowdrive_pipeline.metric_cache.cache import MetricCacheStore
from flowdrive_pipeline.navsim.scene import Scene
from flowdrive_pipeline.parallel import check_failure_rate, run_items
from flowdrive_pipeline.workspace import Workspace


class BuildLog:
    """Picklable: the scenes of one log -> their MetricCaches (maps loaded once per process)."""

    def __init__(self, workspace_root: Path, reference: str = "navsim") -> None:
        self.root = Path(workspace_root)
        self.reference = reference

    def __call__(self, scenes: list[Scene]) -> list:
        from flowdrive_pipeline.navsim.maps import load_map

        workspace = Workspace.at(self.root)
        return [
            build_metric_cache(s, load_map(workspace, s.map_name), self.reference) for s in scenes
        ]


def build_split_metric_cache(
    workspace: Workspace,
    split: str,
    backend: str = "process",
    workers: int | None = None,
    max_failure_rate: float = 0.1,
    reference: str = "navsim",
) -> int:
    """Write `cache/<split>/metric/` for every scene of the split; returns the number cached."""
    from flowdrive_pipeline.navsim.splits import load_scenes

    by_log: dict[str, list[Scene]] = {}
    for scene in load_scenes(workspace, split, progress=False):
        by_log.setdefault(scene.log_name, []).append(scene)
    store = MetricCacheStore(workspace.metric_cache_dir(split))
    done, failures = 0, {}
    items = list(by_log.values())
    for outcome in run_items(
        BuildLog(workspace.root, reference),
        items,
        backend=backend,
        workers=workers,
        desc="metric cache",
    ):
        if outcome.ok:
            store.write_shard(outcome.value)
            done += len(outcome.value)
        else:
            failures.update({s.token: outcome.error for s in outcome.item})
    check_failure_rate("metric cache", failures, sum(len(v) for v in items), max_failure_rate)
    return done
