"""Row-aligned sharded zarr arrays with a valid mask, and the resumable loop that fills them.

Shared by `cache` and `fields`: row i of every array belongs to row i of the cache's
`scenes.parquet`. A row counts as written only when `valid.npy` says so, and that file is
replaced (atomically) only after the row's data is on disk, so no partially written sample is
ever read as valid. `progress.json` holds the fingerprint of the work in progress, so a restart
with the same fingerprint resumes and anything else starts afresh.

zarr creates the arrays (metadata); chunks are encoded by the workers and spliced into shards
by `storage/shards.py`, which also serves the reads.
"""

from __future__ import annotations

import asyncio
import json
import shutil
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import zarr
import zarr.api.asynchronous as zarr_async
from zarr.abc.codec import ArrayBytesCodec, BytesBytesCodec
from zarr.codecs import Crc32cCodec, ZstdCodec
from zarr.core.sync import sync

from flowdrive_pipeline import atomic
from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.parallel import BATCHES_IN_FLIGHT, ITEM_ERRORS, item_error, run_items
from flowdrive_pipeline.storage.shards import ChunkCodec, ShardedRows, open_rows

VALID = "valid.npy"
PROGRESS = "progress.json"
# group -> array -> (per-sample shape, dtype)
Schema = dict[str, dict[str, tuple[tuple[int, ...], str]]]
# what a worker's result splits into: (arrays of one sample, anything else the stage keeps)
Parts = Callable[[Any], tuple[dict[str, np.ndarray], Any]]
Chunks = dict[str, bytes]  # array name -> encoded chunk of one sample
# Small per-sample arrays get 8x larger shards so that they stay few files.
_SMALL_BYTES = 64 * 1024
_SMALL_SHARD_FACTOR = 8


def _shard_rows(shape: tuple[int, ...], dtype: str, shard_size: int, n: int) -> int:
    """Rows per shard; never more than the array has, as every shard's index is written whole
    (16 bytes per row) even when the shard holds fewer rows."""
    nbytes = int(np.prod(shape)) * np.dtype(dtype).itemsize
    rows = shard_size * _SMALL_SHARD_FACTOR if nbytes < _SMALL_BYTES else shard_size
    return max(1, min(rows, n))


class RowStore:
    """Sharded zarr v3 groups (one chunk = one sample, CRC32C per chunk) + `valid.npy`."""

    def __init__(self, folder: Path, schema: Schema) -> None:
        self.folder = Path(folder)
        self.schema = schema

    def create(self, n: int, shard_size: int,
               codecs: Mapping[str, ArrayBytesCodec | BytesBytesCodec] | None = None) -> None:
        """Fresh empty arrays of `n` rows, replacing any earlier content; nothing valid.
        `codecs` replaces zstd level 3 for the named arrays: a compressor after the raw bytes,
        or a serializer such as the image codec. A CRC32C always follows."""
        codecs = codecs or {}
        for group_name, arrays in self.schema.items():
            group = zarr.open_group(self.folder / group_name, mode="w")
            for name, (shape, dtype) in arrays.items():
                rows = _shard_rows(shape, dtype, shard_size, n)
                codec = codecs.get(name, ZstdCodec(level=3))
                if isinstance(codec, ArrayBytesCodec):
                    chain = {"serializer": codec, "compressors": [Crc32cCodec()]}
                else:
                    chain = {"compressors": [codec, Crc32cCodec()]}
                group.create_array(name, shape=(n, *shape), dtype=dtype, chunks=(1, *shape),
                                   shards=(rows, *shape), fill_value=0, **chain)
        self.write_valid(np.zeros(n, bool))

    def valid(self) -> np.ndarray:
        path = self.folder / VALID
        if not path.exists():
            raise DataError(path, "missing: run the stage that writes this folder first")
        return np.load(path, allow_pickle=False)

    def write_valid(self, mask: np.ndarray) -> None:
        with atomic.atomic_path(self.folder / VALID) as tmp, open(tmp, "wb") as f:
            np.save(f, np.asarray(mask, bool))

    def arrays(self) -> dict[str, zarr.Array]:
        """Read-only zarr views of every array (writes go through `write_chunks`)."""
        out: dict[str, zarr.Array] = {}
        for group_name, arrays in self.schema.items():
            group = zarr.open_group(self.folder / group_name, mode="r")
            for name in arrays:
                out[name] = group[name]  # type: ignore[assignment]
        return out

    def sharded(self) -> dict[str, ShardedRows]:
        """Direct access to every array (DataError if one is not in the layout we create)."""
        out: dict[str, ShardedRows] = {}
        for name, path in self.array_paths().items():
            rows = open_rows(path)
            if rows is None:
                raise DataError(path, "not in the cache's sharded layout; delete the folder "
                                "and rerun the stage")
            out[name] = rows
        return out

    def chunk_codecs(self) -> dict[str, ChunkCodec]:
        """Picklable per-array encoders, for workers to encode their own samples."""
        return {name: rows.codec for name, rows in self.sharded().items()}

    def write_chunks(self, rows: Sequence[int], chunks: Sequence[Chunks]) -> None:
        """Store encoded samples at `rows`; each touched shard is rewritten once, atomically."""
        for name, array in self.sharded().items():
            array.write_chunks({int(row): sample[name]
                                for row, sample in zip(rows, chunks, strict=True)})

    def write_rows(self, rows: Sequence[int], samples: Sequence[dict[str, np.ndarray]]) -> None:
        """Encode samples here and store them at `rows`."""
        codecs = self.chunk_codecs()
        self.write_chunks(rows, [encode_sample(codecs, s) for s in samples])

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
    `shards` (cached shard index, one pread per chunk); any other zarr array is read with
    zarr, all of them concurrently in one event-loop round trip (zarr's per-call overhead
    dominates the small arrays)."""

    def __init__(self, paths: dict[str, Path]) -> None:
        self.fast = {name: f for name, p in paths.items() if (f := open_rows(p)) is not None}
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


def encode_sample(codecs: dict[str, ChunkCodec], arrays: dict[str, np.ndarray]) -> Chunks:
    return {name: codec.encode(np.asarray(arrays[name])) for name, codec in codecs.items()}


class RowBatch(Protocol):
    """Items a worker loads itself (`navsim.scene_refs.SceneBatch`): `load()` yields, for each
    of `rows` in order, (key, item, None), or (key, None, reason) for one it cannot load."""

    rows: tuple[int, ...]

    def __len__(self) -> int: ...

    def load(self) -> Iterator[tuple[Any, Any, str | None]]: ...


def fill_rows(
    store: RowStore,
    fn: Callable[[Any], Any],
    batches: Callable[[list[int]], Sequence[RowBatch]],
    *,
    parts: Parts,
    flush_every: int,
    run_kwargs: dict[str, Any],
    before_valid: Callable[[list[Any]], None] | None = None,
    on_flush: Callable[[int], None] | None = None,
) -> tuple[dict[int, str], int]:
    """Run `fn` on the item of every row not yet valid, in the `batches(rows)` the worker loads
    itself; the worker splits its result with `parts` (picklable) and encodes the arrays.
    Every `flush_every` results: chunks, then `before_valid(extras)` (e.g. the metric
    cache), then the valid mask. Returns (row -> failure reason, rows written)."""
    valid = store.valid()
    todo = batches([int(row) for row in np.flatnonzero(~valid)])
    failures: dict[int, str] = {}
    buffer: list[tuple[int, tuple[Chunks, Any]]] = []
    written = 0

    def flush() -> int:
        if not buffer:
            return 0
        rows = [row for row, _ in buffer]
        store.write_chunks(rows, [chunks for _, (chunks, _) in buffer])
        if before_valid is not None:
            before_valid([extra for _, (_, extra) in buffer])
        valid[rows] = True
        store.write_valid(valid)
        count = len(buffer)
        buffer.clear()
        return count

    call = _EncodedBatchCall(fn, parts, store.chunk_codecs())
    for outcome in run_items(call, todo, size=len, in_flight_per_worker=BATCHES_IN_FLIGHT,
                             **run_kwargs):
        results = outcome.value if outcome.ok else [(row, None, outcome.error)
                                                    for row in outcome.item.rows]
        for row, value, error in results:
            if value is None:
                failures[row] = error or "unknown error"
                continue
            buffer.append((row, value))
            if len(buffer) >= flush_every:  # flushes of exactly flush_every rows, in order
                written += flush()
                if on_flush is not None:
                    on_flush(written)
    written += flush()
    return failures, written


def arrays_only(arrays: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], None]:
    """`parts` for workers that return just the arrays."""
    return arrays, None


class _EncodedBatchCall:
    """Picklable `batch -> [(row, (encoded chunks, extra) or None, reason or None)]`, run in the
    worker: a row that fails (to load, or in `fn`) is recorded, the batch's others go on."""

    def __init__(self, fn: Callable[[Any], Any], parts: Parts,
                 codecs: dict[str, ChunkCodec]) -> None:
        self.fn, self.parts, self.codecs = fn, parts, codecs

    def __call__(self, batch: RowBatch) -> list[tuple[int, tuple[Chunks, Any] | None, str | None]]:
        out: list[tuple[int, tuple[Chunks, Any] | None, str | None]] = []
        for row, (_, item, error) in zip(batch.rows, batch.load(), strict=True):
            if error is None:
                try:
                    arrays, extra = self.parts(self.fn(item))
                    out.append((row, (encode_sample(self.codecs, arrays), extra), None))
                    continue
                except ITEM_ERRORS as exc:
                    error = item_error(exc)
            out.append((row, None, error))
        return out
