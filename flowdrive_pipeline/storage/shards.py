"""Direct reads and writes of the cache's own zarr v3 layout (sharded, one chunk per sample).

The layout `storage/rows.py` creates with zarr — `sharding_indexed`, inner codecs
bytes -> zstd -> crc32c or flowdrive.image -> crc32c, index bytes -> crc32c at the end of the
shard (zarr v3 sharding spec) — is simple enough to handle without zarr, and doing so pays:

- Reads: zarr's per-call overhead is 1.3-2.6 ms per array read, more than decoding a sample
  costs. `ShardedRows.row` caches each shard's index and reads a chunk with one `pread`.
- Writes: `ChunkCodec` is picklable, so stage workers encode their own samples (WebP costs
  13-75 ms a camera) and the main process only splices bytes into shards; with zarr it encoded
  every chunk itself and became the bottleneck of a wide process pool. Each shard is rewritten
  whole and atomically (temp file + rename), so a crash never leaves a torn shard.

Any other layout gives None from `open_rows`, and callers keep using zarr. CRC32C checksums are
verified on every read; plain zarr reads what this module writes (tests check both ways).
"""

from __future__ import annotations

import json
import os
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from numcodecs import CRC32C, Zstd

from flowdrive_pipeline import atomic
from flowdrive_pipeline.storage.image_codec import CODEC_NAME as IMAGE_CODEC
from flowdrive_pipeline.storage.image_codec import decode_image, encode_image

EMPTY = np.uint64(2**64 - 1)  # offset/nbytes of a chunk that was never written (spec)
_CRC = CRC32C()
_ZSTD = Zstd()  # decoding needs no level
_ZSTD_CHAIN = ("bytes", "zstd", "crc32c")
_IMAGE_CHAIN = (IMAGE_CODEC, "crc32c")


@dataclass(frozen=True)
class ChunkCodec:
    """One row <-> the bytes of its chunk (CRC32C included), for one of the cache's chains."""

    chain: tuple[str, ...]  # inner codec names, _ZSTD_CHAIN or _IMAGE_CHAIN
    config: tuple[tuple[str, Any], ...]  # the first non-bytes codec's configuration

    def encode(self, row: np.ndarray) -> bytes:
        options = dict(self.config)
        if self.chain == _IMAGE_CHAIN:
            data = encode_image(row, options["format"], options["level"])
        else:
            raw = np.ascontiguousarray(row, row.dtype.newbyteorder("<"))
            data = Zstd(level=options.get("level", 0)).encode(raw)
        return bytes(_CRC.encode(data))

    def decode(self, chunk: bytes, shape: tuple[int, ...], dtype: np.dtype) -> np.ndarray:
        """RuntimeError on a checksum mismatch, ValueError on undecodable bytes."""
        data = _CRC.decode(chunk)
        if self.chain == _IMAGE_CHAIN:
            return decode_image(data, shape)
        out = np.empty(shape, dtype)  # writable, so torch.from_numpy is safe
        _ZSTD.decode(data, out=out)
        return out


@dataclass
class ShardedRows:
    """One sharded array whose chunks are single rows along axis 0."""

    path: Path
    shape: tuple[int, ...]
    dtype: np.dtype
    shard_rows: int
    fill_value: float
    codec: ChunkCodec
    _index: dict[int, tuple[tuple[int, ...], np.ndarray]] = field(default_factory=dict)

    def _shard_file(self, shard: int) -> Path:
        return self.path.joinpath("c", str(shard), *["0"] * (len(self.shape) - 1))

    def _shard_index(self, shard: int, f: BinaryIO) -> np.ndarray:
        """(shard_rows, 2) offsets/nbytes of the open shard file `f`, cached until the file
        is replaced (the stamp comes from the open descriptor, so index and data agree)."""
        stat = os.fstat(f.fileno())
        stamp = (stat.st_ino, stat.st_mtime_ns, stat.st_size)
        cached = self._index.get(shard)
        if cached is None or cached[0] != stamp:
            size = self.shard_rows * 16 + 4  # uint64 pairs + crc32c
            raw = _CRC.decode(os.pread(f.fileno(), size, stat.st_size - size))
            cached = (stamp, np.frombuffer(raw, "<u8").reshape(self.shard_rows, 2))
            self._index[shard] = cached
        return cached[1]

    def row(self, i: int) -> np.ndarray:
        """Row `i` (shape[1:]); the fill value for a row never written."""
        shard, within = divmod(i, self.shard_rows)
        encoded = None
        try:
            with open(self._shard_file(shard), "rb") as f:
                offset, nbytes = self._shard_index(shard, f)[within]
                if offset != EMPTY:
                    encoded = os.pread(f.fileno(), int(nbytes), int(offset))
        except FileNotFoundError:  # a shard never written
            pass
        if encoded is None:
            return np.full(self.shape[1:], self.fill_value, self.dtype)
        return self.codec.decode(encoded, self.shape[1:], self.dtype)

    def write_chunks(self, chunks: dict[int, bytes]) -> None:
        """Store encoded chunks (row -> `codec.encode(row)`), each touched shard rewritten once,
        keeping the chunks already in it."""
        by_shard: dict[int, dict[int, bytes]] = defaultdict(dict)
        for row, chunk in chunks.items():
            shard, within = divmod(row, self.shard_rows)
            by_shard[shard][within] = chunk
        for shard, updates in by_shard.items():
            self._rewrite_shard(shard, updates)

    def _rewrite_shard(self, shard: int, updates: dict[int, bytes]) -> None:
        file = self._shard_file(shard)
        # the kept chunks are views of the shard as read, written out piece by piece: a full
        # shard (1,024 rows) is held once, not three times (read, sliced, joined)
        blobs: list[bytes | memoryview | None] = [None] * self.shard_rows
        if file.exists():
            with open(file, "rb") as f:
                index = self._shard_index(shard, f)
                data = memoryview(f.read())
            for k, (offset, nbytes) in enumerate(index):
                if offset != EMPTY:
                    blobs[k] = data[int(offset) : int(offset + nbytes)]
        for within, chunk in updates.items():
            blobs[within] = chunk
        new_index = np.full((self.shard_rows, 2), EMPTY, "<u8")
        offset = 0
        for k, blob in enumerate(blobs):
            if blob is not None:
                new_index[k] = (offset, len(blob))
                offset += len(blob)
        body = [blob for blob in blobs if blob is not None]
        atomic.write_pieces(file, [*body, bytes(_CRC.encode(new_index.tobytes()))])
        self._index.pop(shard, None)


def open_rows(path: Path) -> ShardedRows | None:
    """Direct access to the array at `path` when it has exactly the cache's layout, else None."""
    meta = json.loads((path / "zarr.json").read_text())
    (codec,) = meta["codecs"] if len(meta["codecs"]) == 1 else (None,)
    if codec is None or codec["name"] != "sharding_indexed":
        return None
    config = codec["configuration"]
    chain = tuple(c["name"] for c in config["codecs"])
    index = [c["name"] for c in config["index_codecs"]]
    shape = tuple(meta["shape"])
    shard_shape = tuple(meta["chunk_grid"]["configuration"]["chunk_shape"])
    if (
        chain not in (_ZSTD_CHAIN, _IMAGE_CHAIN)
        or index != ["bytes", "crc32c"]
        or config.get("index_location", "end") != "end"
        or tuple(config["chunk_shape"]) != (1, *shape[1:])
        or shard_shape[1:] != shape[1:]
        or meta["chunk_key_encoding"]["configuration"].get("separator", "/") != "/"
        or config["codecs"][0].get("configuration", {}).get("endian", "little") != "little"
    ):
        return None
    codec_config = config["codecs"][chain.index("zstd") if chain == _ZSTD_CHAIN else 0]
    chunk_codec = ChunkCodec(chain, tuple(sorted(codec_config.get("configuration", {}).items())))
    dtype = np.dtype(meta["data_type"]).newbyteorder("<")
    return ShardedRows(path, shape, dtype, shard_shape[0], meta["fill_value"], chunk_codec)
