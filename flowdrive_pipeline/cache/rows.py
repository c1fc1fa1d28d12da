"""Row-aligned sharded zarr arrays with a valid mask, and the resumable loop that fills them.

Shared by `cache` and `fields`: row i of every array belongs to row i of the cache's
`scenes.parquet`. A row counts as written only when `valid.npy` says so, and that file is
replaced (atomically) only after the row's data is on disk, so no partially written sample is
ever read as valid. `progress.json` holds the fingerprint of the work in progress, so a restart
with the same fingerprint resumes and anything else starts afresh.
"""

from __future__ import annotations

import asyncio
import json
import shutil
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import zarr
import zarr.api.asynchronous as zarr_async
from zarr.codecs import Crc32cCodec, ZstdCodec
from zarr.core.sync import sync

from flowdrive_pipeline import atomic
from flowdrive_pipeline.cache.shard_reader import open_fast
from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.parallel import run_items

VALID = "valid.npy"
PROGRESS = "progress.json"
# group -> array -> (per-sample shape, dtype)
Schema = dict[str, dict[str, tuple[tuple[int, ...], str]]]
# Small per-sample arrays get 8x larger shards so that they stay few files.
_SMALL_BYTES = 64 * 1024
_SMALL_SHARD_FACTOR = 8


def _shard_rows(shape: tuple[int, ...], dtype: str, shard_size: int) -> int:
    nbytes = int(np.prod(shape)) * np.dtype(dtype).itemsize
    return shard_size * _SMALL_SHARD_FACTOR if nbytes < _SMALL_BYTES else shard_size


class RowStore:
    """Sharded zarr v3 groups (one chunk = one sample, CRC32C per chunk) + `valid.npy`."""

    def __init__(self, folder: Path, schema: Schema) -> None:
        self.folder = Path(folder)
        self.schema = schema

    def create(self, n: int, shard_size: int) -> None:
        """Fresh empty arrays of `n` rows, replacing any earlier content; nothing valid."""
        for group_name, arrays in self.schema.items():
            group = zarr.open_group(self.folder / group_name, mode="w")
            for name, (shape, dtype) in arrays.items():
                rows = _shard_rows(shape, dtype, shard_size)
                group.create_array(
                    name, shape=(n, *shape), dtype=dtype, chunks=(1, *shape),
                    shards=(rows, *shape), compressors=[ZstdCodec(level=3), Crc32cCodec()],
                    fill_value=0,
                )
        self.write_valid(np.zeros(n, bool))

    def valid(self) -> np.ndarray:
        path = self.folder / VALID
        if not path.exists():
            raise DataError(path, "missing: run the stage that writes this folder first")
        return np.load(path, allow_pickle=False)

    def write_valid(self, mask: np.ndarray) -> None:
        with atomic.atomic_path(self.folder / VALID) as tmp, open(tmp, "wb") as f:
            np.save(f, np.asarray(mask, bool))

    def arrays(self, mode: str = "r") -> dict[str, zarr.Array]:
        out: dict[str, zarr.Array] = {}
        for group_name, arrays in self.schema.items():
            group = zarr.open_group(self.folder / group_name, mode=mode)
            for name in arrays:
                out[name] = group[name]  # type: ignore[assignment]
        return out

    def write_rows(self, rows: Sequence[int], samples: Sequence[dict[str, np.ndarray]]) -> None:
        """Write samples at `rows`, one slice write per run of consecutive rows."""
        order = np.argsort(rows)
        rows_sorted = np.asarray(rows)[order]
        runs = np.split(np.arange(len(rows_sorted)), np.flatnonzero(np.diff(rows_sorted) != 1) + 1)
        for name, array in self.arrays("r+").items():
            for run in runs:
                if len(run) == 0:
                    continue
                block = np.stack([samples[order[k]][name] for k in run])  # (R, ...)
                start = int(rows_sorted[run[0]])
                array[start : start + len(run)] = block

    def read_row(self, row: int,
                 arrays: dict[str, zarr.Array] | None = None) -> dict[str, np.ndarray]:
        arrays = arrays or self.arrays()
        return {name: np.asarray(array[row]) for name, array in arrays.items()}


    def array_paths(self) -> dict[str, Path]:
        return {name: self.folder / group / name for group, arrays in self.schema.items()
                for name in arrays}

    def reader(self) -> RowReader:
        return RowReader(self.array_paths())


class RowReader:
    """Reads one row of many arrays. Arrays in the cache's own sharded layout go through
    `shard_reader` (cached shard index, one pread per chunk); any other zarr array is read with
    zarr, all of them concurrently in one event-loop round trip (zarr's per-call overhead
    dominates the small arrays)."""

    def __init__(self, paths: dict[str, Path]) -> None:
        self.fast = {name: f for name, p in paths.items() if (f := open_fast(p)) is not None}
        slow = {name: p for name, p in paths.items() if name not in self.fast}

        async def open_all() -> dict[str, Any]:
            opened = await asyncio.gather(*[zarr_async.open_array(store=str(p), mode="r")
                                            for p in slow.values()])
            return dict(zip(slow, opened, strict=True))

        self.arrays = sync(open_all()) if slow else {}
        self.order = list(paths)

    def read(self, row: int) -> dict[str, np.ndarray]:
        async def read_all() -> list[Any]:
            return await asyncio.gather(*[a.getitem(row) for a in self.arrays.values()])

        values = {name: f.row(row) for name, f in self.fast.items()}
        if self.arrays:
            slow = zip(self.arrays, sync(read_all()), strict=True)
            values.update({name: np.asarray(v) for name, v in slow})
        return {name: values[name] for name in self.order}


def resume_or_reset(folder: Path, fingerprint: str, owned: Sequence[str],
                    create: Callable[[], None]) -> bool:
    """Keep the folder when it holds the same work in progress (True), else delete the `owned`
    entries, call `create` and record the fingerprint (False)."""
    progress = folder / PROGRESS
    resumable = progress.exists() and (folder / VALID).exists()
    if resumable and json.loads(progress.read_text()).get("fingerprint") == fingerprint:
        return True
    for name in (*owned, VALID, PROGRESS):
        path = folder / name
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()
    folder.mkdir(parents=True, exist_ok=True)
    create()
    atomic.write_json(progress, {"fingerprint": fingerprint})
    return False


def fill_rows(
    store: RowStore,
    fn: Callable[[Any], Any],
    items: Sequence[tuple[int, Any]],
    *,
    arrays_of: Callable[[Any], dict[str, np.ndarray]],
    flush_every: int,
    run_kwargs: dict[str, Any],
    before_valid: Callable[[list[Any]], None] | None = None,
    on_flush: Callable[[int], None] | None = None,
) -> tuple[dict[int, str], int]:
    """Run `fn` on every (row, item) not yet valid, flushing every `flush_every` results:
    arrays, then `before_valid(results)` (e.g. the metric cache), then the valid mask.
    Returns (row -> failure reason, rows written)."""
    valid = store.valid()
    todo = [(row, item) for row, item in items if not valid[row]]
    failures: dict[int, str] = {}
    buffer: list[tuple[int, Any]] = []
    written = 0

    def flush() -> int:
        if not buffer:
            return 0
        rows = [row for row, _ in buffer]
        store.write_rows(rows, [arrays_of(value) for _, value in buffer])
        if before_valid is not None:
            before_valid([value for _, value in buffer])
        valid[rows] = True
        store.write_valid(valid)
        count = len(buffer)
        buffer.clear()
        return count

    for outcome in run_items(_RowCall(fn), todo, **run_kwargs):
        row = outcome.item[0]
        if not outcome.ok:
            failures[row] = outcome.error or "unknown error"
            continue
        buffer.append((row, outcome.value))
        if len(buffer) >= flush_every:
            written += flush()
            if on_flush is not None:
                on_flush(written)
    written += flush()
    return failures, written


class _RowCall:
    """Picklable `(row, item) -> fn(item)`."""

    def __init__(self, fn: Callable[[Any], Any]) -> None:
        self.fn = fn

    def __call__(self, row_item: tuple[int, Any]) -> Any:
        return self.fn(row_item[1])
