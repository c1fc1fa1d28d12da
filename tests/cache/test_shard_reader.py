from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import zarr
from zarr.codecs import Crc32cCodec, ZstdCodec

from flowdrive_pipeline.cache.shard_reader import open_fast


def make_array(path: Path, shape: tuple[int, ...], dtype: str, shard_rows: int = 4) -> zarr.Array:
    """The cache's layout (cache/rows.py): one chunk per row, sharded, zstd + crc32c."""
    return zarr.create_array(
        store=str(path), shape=shape, dtype=dtype, chunks=(1, *shape[1:]),
        shards=(shard_rows, *shape[1:]), compressors=[ZstdCodec(level=3), Crc32cCodec()],
        fill_value=0,
    )  # fmt: skip


@pytest.mark.parametrize("dtype", ["uint8", "float32", "bool", "int64"])
def test_rows_equal_zarr_including_unwritten_rows_and_shards(tmp_path: Path, dtype: str) -> None:
    array = make_array(tmp_path / "a", (10, 3, 5), dtype)
    data = (np.random.default_rng(0).normal(size=(10, 3, 5)) * 50).astype(dtype)
    array[:3] = data[:3]  # shard 0 partly written, shard 1 and 2 never written
    array[9] = data[9]
    fast = open_fast(tmp_path / "a")
    assert fast is not None
    for i in range(10):
        np.testing.assert_array_equal(fast.row(i), array[i])
    array[5] = data[5]  # a shard written after the index was cached is seen
    np.testing.assert_array_equal(fast.row(5), data[5])


def test_other_layouts_fall_back_to_zarr(tmp_path: Path) -> None:
    zarr.create_array(store=str(tmp_path / "plain"), shape=(4, 3), dtype="f4", chunks=(2, 3))
    assert open_fast(tmp_path / "plain") is None


def test_a_corrupt_chunk_raises(tmp_path: Path) -> None:
    array = make_array(tmp_path / "a", (4, 64), "float32")
    array[:] = np.arange(256, dtype=np.float32).reshape(4, 64)
    shard = tmp_path / "a" / "c" / "0" / "0"
    raw = bytearray(shard.read_bytes())
    raw[10] ^= 0xFF  # inside the first chunk
    shard.write_bytes(bytes(raw))
    with pytest.raises(RuntimeError):
        open_fast(tmp_path / "a").row(0)
