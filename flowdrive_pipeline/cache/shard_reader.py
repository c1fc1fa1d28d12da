"""A fast single-row reader for the cache's own zarr v3 layout (sharded, one chunk per sample).

zarr's per-call overhead is 1.3-2.6 ms per array read, more than decoding a sample costs. This
reader understands exactly the layout `cache/rows.py` writes — `sharding_indexed` with inner codecs
bytes -> zstd -> crc32c, index bytes -> crc32c at the end of the shard (zarr v3 sharding spec) —
caches each shard's index, and reads a chunk with one `pread`. Any other layout returns None from
`open_fast`, and the caller keeps using zarr. CRC32C checksums are verified on every read.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numcodecs import CRC32C, Zstd

EMPTY = np.uint64(2**64 - 1)  # offset/nbytes of a chunk that was never written (spec)
_CRC = CRC32C()
_ZSTD = Zstd()


@dataclass
class FastShardedArray:
    """One sharded array whose chunks are single rows along axis 0."""

    path: Path
    shape: tuple[int, ...]
    dtype: np.dtype
    shard_rows: int
    fill_value: float
    _index: dict[int, tuple[tuple[int, int], np.ndarray]] = field(default_factory=dict)

    def _shard_file(self, shard: int) -> Path:
        return self.path.joinpath("c", str(shard), *["0"] * (len(self.shape) - 1))

    def _shard_index(self, shard: int) -> tuple[Path, np.ndarray | None]:
        """(file, (shard_rows, 2) offsets/nbytes or None when the shard was never written),
        re-read when the file changed on disk."""
        file = self._shard_file(shard)
        if not file.exists():
            self._index.pop(shard, None)
            return file, None
        stat = file.stat()
        stamp = (stat.st_mtime_ns, stat.st_size)
        cached = self._index.get(shard)
        if cached is None or cached[0] != stamp:
            size = self.shard_rows * 16 + 4  # uint64 pairs + crc32c
            with open(file, "rb") as f:
                f.seek(-size, os.SEEK_END)
                raw = _CRC.decode(f.read(size))
            cached = (stamp, np.frombuffer(raw, "<u8").reshape(self.shard_rows, 2))
            self._index[shard] = cached
        return file, cached[1]

    def row(self, i: int) -> np.ndarray:
        """Row `i` (shape[1:]); the fill value for a row never written."""
        shard, within = divmod(i, self.shard_rows)
        file, index = self._shard_index(shard)
        offset, nbytes = index[within] if index is not None else (EMPTY, EMPTY)
        if offset == EMPTY:
            return np.full(self.shape[1:], self.fill_value, self.dtype)
        with open(file, "rb") as f:
            encoded = os.pread(f.fileno(), int(nbytes), int(offset))
        out = np.empty(self.shape[1:], self.dtype)  # writable, so torch.from_numpy is safe
        _ZSTD.decode(_CRC.decode(encoded), out=out)
        return out


def open_fast(path: Path) -> FastShardedArray | None:
    """The fast reader for `path` when it has exactly the cache's layout, else None."""
    meta = json.loads((path / "zarr.json").read_text())
    (codec,) = meta["codecs"] if len(meta["codecs"]) == 1 else (None,)
    if codec is None or codec["name"] != "sharding_indexed":
        return None
    config = codec["configuration"]
    inner = [c["name"] for c in config["codecs"]]
    index = [c["name"] for c in config["index_codecs"]]
    shape = tuple(meta["shape"])
    shard_shape = tuple(meta["chunk_grid"]["configuration"]["chunk_shape"])
    one_row = (1, *shape[1:])
    if (
        inner != ["bytes", "zstd", "crc32c"]
        or index != ["bytes", "crc32c"]
        or config.get("index_location", "end") != "end"
        or tuple(config["chunk_shape"]) != one_row
        or shard_shape[1:] != shape[1:]
        or meta["chunk_key_encoding"]["configuration"].get("separator", "/") != "/"
        or config["codecs"][0].get("configuration", {}).get("endian", "little") != "little"
    ):
        return None
    dtype = np.dtype(meta["data_type"]).newbyteorder("<")
    return FastShardedArray(path, shape, dtype, shard_shape[0], meta["fill_value"])
