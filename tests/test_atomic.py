from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flowdrive_pipeline import atomic


def test_interrupted_write_keeps_old_file(tmp_path: Path) -> None:
    target = tmp_path / "out.txt"
    atomic.write_text(target, "old")
    with pytest.raises(RuntimeError), atomic.atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("killed")
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]  # no temp debris


def test_directory_target_is_replaced_whole(tmp_path: Path) -> None:
    target = tmp_path / "store"
    target.mkdir()
    (target / "stale").write_text("x")
    with atomic.atomic_path(target) as tmp:
        tmp.mkdir()
        (tmp / "fresh").write_text("y")
    assert [p.name for p in target.iterdir()] == ["fresh"]


def test_json_handles_numpy(tmp_path: Path) -> None:
    atomic.write_json(tmp_path / "a.json", {"x": np.float32(1.5), "v": np.arange(3)})
    assert '"x": 1.5' in (tmp_path / "a.json").read_text()


def test_pieces_are_written_as_their_concatenation(tmp_path: Path) -> None:
    target = tmp_path / "out.bin"
    data = memoryview(b"0123456789")
    atomic.write_pieces(target, [data[2:5], b"", b"ab", data[:1]])
    assert target.read_bytes() == b"234ab0"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.bin"]
