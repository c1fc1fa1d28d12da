from __future__ import annotations

from pathlib import Path

import numpy as np

from flowdrive_pipeline.storage.rows import PROGRESS, RowStore, resume_or_reset

SCHEMA = {"g.zarr": {"a": ((2, 3), "float32"), "b": ((4,), "uint8")}}


def _sample(i: int) -> dict[str, np.ndarray]:
    return {"a": np.full((2, 3), i, np.float32), "b": np.arange(4, dtype=np.uint8) + i}


def test_write_rows_in_any_order_lands_on_the_right_rows(tmp_path: Path) -> None:
    store = RowStore(tmp_path, SCHEMA)
    store.create(10, shard_size=3)
    rows = [7, 2, 3, 9, 4]  # runs [2, 3, 4], [7], [9], across shard borders
    store.write_rows(rows, [_sample(r) for r in rows])
    a = np.asarray(store.arrays()["a"][:])
    for r in range(10):
        np.testing.assert_array_equal(a[r], r if r in rows else 0)
    np.testing.assert_array_equal(store.read_row(9)["b"], [9, 10, 11, 12])
    assert not store.valid().any()  # writing data never marks rows valid by itself


def test_resume_or_reset_keeps_matching_work_only(tmp_path: Path) -> None:
    store = RowStore(tmp_path, SCHEMA)
    created = []

    def create() -> None:
        created.append(1)
        store.create(4, 2)

    assert resume_or_reset(tmp_path, "fp-1", ("g.zarr",), create) is False
    store.write_valid(np.array([True, False, True, False]))
    assert resume_or_reset(tmp_path, "fp-1", ("g.zarr",), create) is True
    assert store.valid().sum() == 2 and len(created) == 1
    assert resume_or_reset(tmp_path, "fp-2", ("g.zarr",), create) is False
    assert not store.valid().any() and len(created) == 2
    assert "fp-2" in (tmp_path / PROGRESS).read_text()
