"""`flowdrive cache --verify`: re-read every valid sample and report the corrupt ones.

Every chunk carries a CRC32C checksum, so a flipped byte or truncated shard fails to decode.
Corrupt rows are unmarked in `valid.npy` and the manifest is removed, so the next
`flowdrive cache` recomputes exactly those rows.
"""

from __future__ import annotations

import numpy as np
from tqdm import tqdm

from flowdrive_pipeline.cache.store import SCHEMA, CacheStore
from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.manifest import MANIFEST_NAME, read_manifest
from flowdrive_pipeline.workspace import Workspace

# What zarr / numcodecs raise for unreadable or corrupt chunks (checksum, zstd frame, short read).
DECODE_ERRORS: tuple[type[BaseException], ...] = (ValueError, RuntimeError, OSError, KeyError)


def _row_problem(sample: dict[str, np.ndarray]) -> str | None:
    for group in SCHEMA.values():
        for name, (shape, _) in group.items():
            value = sample[name]
            if value.shape != shape:
                return f"{name} has shape {value.shape}, expected {shape}"
            if value.dtype.kind == "f" and not np.all(np.isfinite(value)):
                return f"{name} holds non-finite values"
    return None


def verify_cache(workspace: Workspace, split: str, progress: bool = True) -> dict[str, str]:
    """token -> problem for every valid row that cannot be read back intact."""
    store = CacheStore(workspace.cache_dir(split))
    tokens = store.tokens()
    valid = store.valid()
    reader = store.reader()  # CRC-checked direct reads
    manifest = read_manifest(store.folder)
    with_metric = manifest is None or bool(manifest.params.get("metric_cache", True))
    metric_tokens = _metric_tokens(workspace, split) if with_metric else set()
    corrupt: dict[str, str] = {}
    for row in tqdm(np.flatnonzero(valid), desc=f"verify {split}", disable=not progress):
        try:
            problem = _row_problem(reader.read(int(row)))
        except DECODE_ERRORS as exc:
            problem = f"unreadable ({type(exc).__name__}: {exc})"
        if problem is None and with_metric and tokens[row] not in metric_tokens:
            problem = "no metric cache entry"
        if problem is not None:
            corrupt[tokens[row]] = problem
            valid[row] = False
    if corrupt:
        store.write_valid(valid)
        (store.folder / MANIFEST_NAME).unlink(missing_ok=True)
    return corrupt


def _metric_tokens(workspace: Workspace, split: str) -> set[str]:
    from flowdrive_pipeline.metric_cache.cache import MetricCacheStore

    try:
        return MetricCacheStore(workspace.metric_cache_dir(split)).tokens()
    except DataError:  # an unreadable shard: every row relying on it is reported below
        return set()
