"""The predictions parquet (DESIGN.md): one row per (token, mode).

Columns: `token` (str), `mode` (int32), `score` (float32), `selected` (bool, exactly one per
token), `poses` (24 float32 = 8 x (x, y, heading) in the current ego frame).
Written by `flowdrive predict` and by baseline agents; read by `flowdrive evaluate`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from flowdrive_pipeline import atomic
from flowdrive_pipeline.errors import DataError

NUM_POSES = 8
SCHEMA = pa.schema(
    [
        ("token", pa.string()),
        ("mode", pa.int32()),
        ("score", pa.float32()),
        ("selected", pa.bool_()),
        ("poses", pa.list_(pa.float32(), NUM_POSES * 3)),
    ]
)


@dataclass(frozen=True)
class Predictions:
    """All modes of all tokens; `poses` (R, 8, 3) row-aligned with the other columns (R,)."""

    token: np.ndarray  # (R,) str
    mode: np.ndarray  # (R,) int32
    score: np.ndarray  # (R,) float32
    selected: np.ndarray  # (R,) bool
    poses: np.ndarray  # (R, 8, 3) float32

    def selected_by_token(self) -> dict[str, np.ndarray]:
        """token -> its selected (8, 3) trajectory (the last one wins if a token has several)."""
        rows = np.flatnonzero(self.selected)
        return {str(self.token[i]): self.poses[i] for i in rows}


def write_predictions(
    path: str | Path,
    tokens: list[str],
    poses: np.ndarray,
    scores: np.ndarray | None = None,
    selected: np.ndarray | None = None,
) -> None:
    """Write K modes per token: `poses` (T, K, 8, 3), `scores` (T, K), `selected` (T,) mode index.

    Defaults: one score of 1 per mode, and the highest-scoring mode selected.
    """
    poses = np.asarray(poses, dtype=np.float32)
    num_tokens, num_modes = poses.shape[:2]
    if scores is None:
        scores = np.ones((num_tokens, num_modes), np.float32)
    if selected is None:
        selected = np.argmax(scores, axis=1)
    is_selected = np.arange(num_modes)[None, :] == np.asarray(selected)[:, None]  # (T, K)
    table = pa.table(
        {
            "token": np.repeat(np.asarray(tokens, dtype=object), num_modes),
            "mode": np.tile(np.arange(num_modes, dtype=np.int32), num_tokens),
            "score": np.asarray(scores, np.float32).reshape(-1),
            "selected": is_selected.reshape(-1),
            "poses": list(poses.reshape(num_tokens * num_modes, NUM_POSES * 3)),
        },
        schema=SCHEMA,
    )
    atomic.write_parquet(path, table)


def _not_parquet(path: Path, exc: Exception) -> DataError:
    first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return DataError(path, f"not a readable parquet file ({first[:160]})")


def read_table(path: Path) -> pa.Table:
    """The parquet table at `path`; a file that is not parquet (or unreadable) names itself."""
    try:
        return pq.read_table(path)
    except (pa.ArrowException, OSError) as exc:
        raise _not_parquet(path, exc) from None


def check_parquet(path: Path) -> None:
    """DataError naming `path` unless its parquet footer reads (cheap: no data is read)."""
    try:
        pq.read_metadata(path)
    except (pa.ArrowException, OSError) as exc:
        raise _not_parquet(path, exc) from None


def read_predictions(path: str | Path) -> Predictions:
    """Read a predictions parquet; wrong columns or pose lengths name the file."""
    path = Path(path)
    if not path.exists():
        raise DataError(path, "predictions file not found")
    table = read_table(path)
    missing = set(SCHEMA.names) - set(table.column_names)
    if missing:
        raise DataError(path, f"missing columns {sorted(missing)}")
    flat = table.column("poses").combine_chunks()
    lengths = np.asarray(flat.value_lengths())
    if len(lengths) and (lengths != NUM_POSES * 3).any():
        raise DataError(path, f"`poses` must hold {NUM_POSES * 3} floats per row")
    values = np.asarray(flat.flatten(), dtype=np.float32)
    return Predictions(
        token=np.asarray(table.column("token").to_pylist(), dtype=object),
        mode=table.column("mode").to_numpy().astype(np.int32),
        score=table.column("score").to_numpy().astype(np.float32),
        selected=table.column("selected").to_numpy(zero_copy_only=False).astype(bool),
        poses=values.reshape(-1, NUM_POSES, 3),
    )


def read_selected_lenient(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """The selected trajectory per token, never failing on a bad row.

    Returns (token -> (8, 3) float64 poses, token -> reason) where a token is invalid when its
    selected row has the wrong number of floats or non-finite values, when it has no selected
    row, or when several rows are selected. A missing file or missing columns still raise
    DataError (nothing can be scored then).
    """
    path = Path(path)
    if not path.exists():
        raise DataError(path, "predictions file not found")
    table = read_table(path)
    missing = {"token", "selected", "poses"} - set(table.column_names)
    if missing:
        raise DataError(path, f"missing columns {sorted(missing)}")
    tokens = [str(t) for t in table.column("token").to_pylist()]
    selected = np.asarray(table.column("selected").to_pylist(), dtype=object)
    poses = table.column("poses").to_pylist()
    good: dict[str, np.ndarray] = {}
    bad: dict[str, str] = {}
    count: dict[str, int] = {}
    for token, is_selected, row in zip(tokens, selected, poses, strict=True):
        count.setdefault(token, 0)
        if not is_selected:
            continue
        count[token] += 1
        if row is None or len(row) != NUM_POSES * 3:
            bad[token] = (
                f"selected poses hold {0 if row is None else len(row)} floats, need {NUM_POSES * 3}"
            )
            continue
        values = np.asarray([np.nan if v is None else v for v in row], np.float64).reshape(
            NUM_POSES, 3
        )
        if not np.isfinite(values).all():
            bad[token] = "selected poses contain NaN or inf"
            continue
        good[token] = values
    for token, n in count.items():
        if n == 0:
            bad[token] = "no selected mode"
        elif n > 1:
            bad[token] = f"{n} selected modes, need exactly 1"
    for token in bad:
        good.pop(token, None)
    return good, bad
