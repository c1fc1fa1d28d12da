"""The cache's on-disk form: sharded zarr v3 arrays, a scene index and a valid mask.

    data/cache/<split>/features.zarr   camera (N, 3, 256, 1024) uint8 (each chunk one
                                       lossless WebP; JPEG or zstd when configured),
                                       lidar_bev (N, 1, 256, 256) uint8 counts 0..5,
                                       lidar_history (N, 3, 256, 256) uint8, status (N, 8)
    data/cache/<split>/targets.zarr    trajectory (N, 8, 3) f32, agent_states (N, 30, 5) f32,
                                       agent_labels (N, 30) bool, bev_semantic (N, 128, 256) uint8,
                                       red_light (N, 128, 256) uint8, agent_velocity (N, 30, 2),
                                       pedestrian_states / _labels / _velocity (N, 16, ...)
    data/cache/<split>/scenes.parquet  row i describes row i of every array
    data/cache/<split>/valid.npy       (N,) bool, rewritten atomically only after a flush of data

One chunk is one sample; a shard holds `shard_size` samples of the large arrays (8x that of the
small ones), so a navtrain-sized split is a few hundred files.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
from zarr.abc.codec import ArrayBytesCodec, BytesBytesCodec

from flowdrive_pipeline import atomic
from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.manifest import MANIFEST_NAME, read_manifest
from flowdrive_pipeline.navsim.scene import Scene
from flowdrive_pipeline.navsim.scene_refs import SceneRef
from flowdrive_pipeline.storage.image_codec import ImageCodec
from flowdrive_pipeline.storage.rows import VALID, RowStore, Schema
from flowdrive_pipeline.workspace import Workspace

FEATURES = "features.zarr"
TARGETS = "targets.zarr"
SCENES = "scenes.parquet"
__all__ = ["FEATURES", "SCENES", "SCHEMA", "TARGETS", "VALID", "CacheStore", "require_cache",
           "scene_index"]

SCHEMA: Schema = {
    FEATURES: {
        "camera": ((3, 256, 1024), "uint8"),
        "lidar_bev": ((1, 256, 256), "uint8"),
        "lidar_history": ((3, 256, 256), "uint8"),
        "status": ((8,), "float32"),
    },
    TARGETS: {
        "trajectory": ((8, 3), "float32"),
        "agent_states": ((30, 5), "float32"),
        "agent_labels": ((30,), "bool"),
        "bev_semantic": ((128, 256), "uint8"),
        "red_light": ((128, 256), "uint8"),
        "agent_velocity": ((30, 2), "float32"),
        "pedestrian_states": ((16, 5), "float32"),
        "pedestrian_labels": ((16,), "bool"),
        "pedestrian_velocity": ((16, 2), "float32"),
    },
}


def scene_index(scenes: Sequence[SceneRef] | Sequence[Scene]) -> pa.Table:
    """The rows of `scenes.parquet`, in cache row order."""
    refs = [s if isinstance(s, SceneRef) else SceneRef.of(s, "") for s in scenes]
    return pa.table({
        "token": [s.token for s in refs],
        "log_name": [s.log_name for s in refs],
        "map_name": [s.map_name for s in refs],
        "data_split": [s.data_split for s in refs],
        "timestamp": pa.array([s.timestamp for s in refs], pa.int64()),
        "previous_token": [s.previous_token for s in refs],
        "scene_token": [s.scene_token for s in refs],
    })


class CacheStore(RowStore):
    """The arrays, scene index and valid mask of one split's cache folder."""

    def __init__(self, folder: Path) -> None:
        super().__init__(folder, SCHEMA)

    def create_for(self, scenes: Sequence[SceneRef] | Sequence[Scene], shard_size: int,
                   camera: ArrayBytesCodec | BytesBytesCodec | None = None) -> None:
        """Fresh empty arrays for `scenes` and their scene index; the camera's codec is
        `camera` (default: one lossless WebP per chunk)."""
        self.create(len(scenes), shard_size, {"camera": camera or ImageCodec()})
        atomic.write_parquet(self.folder / SCENES, scene_index(scenes))

    def scenes(self) -> pa.Table:
        path = self.folder / SCENES
        if not path.exists():
            raise DataError(path, "missing: run `flowdrive cache` for this split first")
        return pq.read_table(path)

    def tokens(self) -> list[str]:
        return self.scenes().column("token").to_pylist()


def require_cache(workspace: Workspace, split: str) -> str:
    """The fingerprint of the complete cache of `split` (DataError naming the fix if none)."""
    folder = workspace.cache_dir(split)
    manifest = read_manifest(folder)
    if manifest is None:
        raise DataError(folder / MANIFEST_NAME, f"cache of split {split} is missing or "
                        f"incomplete: run `flowdrive cache --split {split}` first")
    return manifest.fingerprint
