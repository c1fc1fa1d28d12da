from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import zarr
from zarr.codecs import Crc32cCodec, ZstdCodec

from flowdrive_pipeline.storage.shards import open_rows


def make_array(path: Path, shape: tuple[int, ...], dtype: str, shard_rows: int = 4) -> zarr.Array:
    """The cache's layout (storage/rows.py): one chunk per row, sharded, zstd + crc32c."""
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
    fast = open_rows(tmp_path / "a")
    assert fast is not None
    for i in range(10):
        np.testing.assert_array_equal(fast.row(i), array[i])
    array[5] = data[5]  # a shard written after the index was cached is seen
    np.testing.assert_array_equal(fast.row(5), data[5])


def test_other_layouts_fall_back_to_zarr(tmp_path: Path) -> None:
    zarr.create_array(store=str(tmp_path / "plain"), shape=(4, 3), dtype="f4", chunks=(2, 3))
    assert open_rows(tmp_path / "plain") is None


def test_a_corrupt_chunk_raises(tmp_path: Path) -> None:
    array = make_array(tmp_path / "a", (4, 64), "float32")
    array[:] = np.arange(256, dtype=np.float32).reshape(4, 64)
    shard = tmp_path / "a" / "c" / "0" / "0"
    raw = bytearray(shard.read_bytes())
    raw[10] ^= 0xFF  # inside the first chunk
    shard.write_bytes(bytes(raw))
    with pytest.raises(RuntimeError):
        open_rows(tmp_path / "a").row(0)


@pytest.mark.parametrize("dtype", ["uint8", "float32", "bool", "int64"])
def test_written_chunks_read_back_by_zarr_and_directly(tmp_path: Path, dtype: str) -> None:
    array = make_array(tmp_path / "a", (10, 3, 5), dtype)
    rows = open_rows(tmp_path / "a")
    data = (np.random.default_rng(1).normal(size=(10, 3, 5)) * 50).astype(dtype)
    rows.write_chunks({i: rows.codec.encode(data[i]) for i in (0, 2, 5)})
    rows.write_chunks({1: rows.codec.encode(data[1]), 2: rows.codec.encode(data[7])})
    expected = np.zeros_like(data)
    expected[[0, 1, 5]] = data[[0, 1, 5]]
    expected[2] = data[7]  # rewritten, the neighbours in its shard kept
    np.testing.assert_array_equal(array[:], expected)
    for i in range(10):
        np.testing.assert_array_equal(rows.row(i), expected[i])
    leftovers = [p for p in (tmp_path / "a").rglob("*") if p.name.startswith(".")]
    assert leftovers == []  # atomic writes leave no temporary files


def test_image_chunks_round_trip(tmp_path: Path) -> None:
    from flowdrive_pipeline.storage.image_codec import ImageCodec

    zarr.create_array(store=str(tmp_path / "cam"), shape=(3, 3, 16, 32), dtype="uint8",
                      chunks=(1, 3, 16, 32), shards=(2, 3, 16, 32), fill_value=0,
                      serializer=ImageCodec(format="webp-lossless", level=0),
                      compressors=[Crc32cCodec()])
    rows = open_rows(tmp_path / "cam")
    images = np.random.default_rng(2).integers(0, 256, (3, 3, 16, 32), dtype=np.uint8)
    rows.write_chunks({i: rows.codec.encode(images[i]) for i in range(3)})
    np.testing.assert_array_equal(zarr.open_array(str(tmp_path / "cam"), mode="r")[:], images)
    np.testing.assert_array_equal(rows.row(2), images[2])


def test_a_shard_rewritten_in_flushes_has_the_bytes_of_one_written_at_once(tmp_path: Path) -> None:
    """Rewriting keeps the other chunks as views of the shard read: the file is the same."""
    data = (np.random.default_rng(2).normal(size=(8, 3, 5)) * 50).astype("float32")
    files = []
    for name, flushes in (("once", [range(8)]), ("flushed", [range(3), range(3, 6), range(6, 8)])):
        make_array(tmp_path / name, (8, 3, 5), "float32", shard_rows=8)
        rows = open_rows(tmp_path / name)
        for flush in flushes:
            rows.write_chunks({i: rows.codec.encode(data[i]) for i in flush})
        files.append((tmp_path / name / "c" / "0" / "0" / "0").read_bytes())
    assert files[0] == files[1]
