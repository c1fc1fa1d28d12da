"""Fingerprint of the raw inputs a set of scenes is read from, for the manifests of the stages
that cache them (`flowdrive cache`, the metric-only cache of `evaluate --build-metric-cache`
and `curate`): a rebuilt world or map changes it, so nothing made from the old one is reused.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from flowdrive_pipeline.manifest import stable_hash
from flowdrive_pipeline.navsim.scene import Scene
from flowdrive_pipeline.workspace import TWO_STAGE_SUFFIX, Workspace

if TYPE_CHECKING:
    from flowdrive_pipeline.navsim.scene_refs import SceneRef


def file_stat(path: Path) -> list[int | str]:
    """Name, size and mtime (cheap identity of a file that is replaced, never edited)."""
    if not path.exists():
        return [str(path.name), "missing"]
    st = path.stat()
    return [str(path.name), st.st_size, st.st_mtime_ns]


def inputs_fingerprint(workspace: Workspace,
                       scenes: Sequence[Scene] | Sequence[SceneRef]) -> dict[str, str]:
    """Tokens in row order plus size/mtime of the log pickles and map files they come from.

    Sensor blobs are not hashed (hundreds of GB on real data); they are immutable in NAVSIM.
    """
    logs = sorted({(s.data_split, s.log_name) for s in scenes})
    log_stats = [file_stat(workspace.logs_dir(split) / f"{log}.pkl") for split, log in logs]
    maps = sorted({s.map_name for s in scenes})
    map_files = [p for m in maps for p in sorted((workspace.raw_maps / m).glob("*/map.gpkg"))]
    map_stats = [file_stat(p) for p in map_files]
    inputs = {
        "scenes": stable_hash([s.token for s in scenes]),
        "logs": stable_hash(log_stats),
        "maps": stable_hash(map_stats),
    }
    synthetic = [s for s in scenes if s.data_split.endswith(TWO_STAGE_SUFFIX)]
    if synthetic:  # two-stage follow-ups live in one pickle each, not in a log
        pickles = [workspace.synthetic_scenes_dir(s.data_split) / f"{s.token}.pkl"
                   for s in synthetic]  # fmt: skip
        inputs["synthetic_scenes"] = stable_hash([file_stat(p) for p in pickles])
    return inputs
