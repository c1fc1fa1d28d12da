from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.predictions import read_predictions, write_predictions


def test_round_trip_selects_best_mode(tmp_path: Path) -> None:
    poses = np.random.default_rng(0).normal(size=(2, 3, 8, 3)).astype(np.float32)
    scores = np.array([[0.1, 0.7, 0.2], [0.9, 0.05, 0.05]])
    write_predictions(tmp_path / "p.parquet", ["a", "b"], poses, scores)
    back = read_predictions(tmp_path / "p.parquet")
    chosen = back.selected_by_token()
    np.testing.assert_array_equal(chosen["a"], poses[0, 1])
    np.testing.assert_array_equal(chosen["b"], poses[1, 0])
    assert back.selected.sum() == 2 and len(back.token) == 6


def test_missing_file_and_columns(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="not found"):
        read_predictions(tmp_path / "none.parquet")
    pq.write_table(pa.table({"token": ["a"]}), tmp_path / "bad.parquet")
    with pytest.raises(DataError, match="bad.parquet: missing columns"):
        read_predictions(tmp_path / "bad.parquet")
