from __future__ import annotations

import os
import pickle
from collections import OrderedDict
from pathlib import Path

import numpy as np
import pytest

from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.navsim.safe_pickle import load_pickle


class _Exploit:
    def __init__(self, target: Path) -> None:
        self.target = target

    def __reduce__(self) -> tuple:
        return (os.system, (f"touch {self.target}",))


def _frame_like() -> list[dict]:
    return [{
        "token": "a" * 16,
        "timestamp": 1_600_000_000_000_000,
        "ego2global_translation": np.array([1.0, 2.0, 3.0]),
        "gt_boxes": np.arange(14, dtype=np.float32).reshape(2, 7),
        "gt_names": np.array(["vehicle", "pedestrian"]),
        "mask": np.array([True, False]),
        "frame_idx": np.int64(7),
        "speed": np.float32(1.5),
        "traffic_lights": [(12, True)],
        "cams": OrderedDict(CAM_F0={"data_path": "log/CAM_F0/x.jpg"}),
        "ids": {1, 2},
        "raw": b"\x00\xff",
        "none": None,
    }]


@pytest.mark.parametrize("protocol", [2, 4, 5])
def test_allowed_containers_scalars_and_arrays_load(tmp_path: Path, protocol: int) -> None:
    path = tmp_path / "log.pkl"
    path.write_bytes(pickle.dumps(_frame_like(), protocol=protocol))
    got = load_pickle(path)[0]
    expected = _frame_like()[0]
    assert got["token"] == expected["token"] and got["timestamp"] == expected["timestamp"]
    np.testing.assert_array_equal(got["gt_boxes"], expected["gt_boxes"])
    assert got["gt_boxes"].dtype == np.float32
    assert got["gt_names"].tolist() == ["vehicle", "pedestrian"]
    assert got["frame_idx"] == 7 and isinstance(got["frame_idx"], np.int64)
    assert got["cams"]["CAM_F0"]["data_path"] == "log/CAM_F0/x.jpg"
    assert got["traffic_lights"] == [(12, True)] and got["ids"] == {1, 2}
    assert got["raw"] == b"\x00\xff" and got["mask"].dtype == bool


def test_os_system_pickle_is_refused_and_never_runs(tmp_path: Path) -> None:
    marker = tmp_path / "pwned"
    path = tmp_path / "evil.pkl"
    path.write_bytes(pickle.dumps([{"token": "x", "payload": _Exploit(marker)}]))
    with pytest.raises(DataError, match=r"forbidden pickle global (posix|nt)\.system") as err:
        load_pickle(path)
    assert str(path) in str(err.value)
    assert not marker.exists()


def test_arbitrary_class_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "cls.pkl"
    path.write_bytes(pickle.dumps(Path("/etc")))
    with pytest.raises(DataError, match="forbidden pickle global pathlib"):
        load_pickle(path)


def test_truncated_and_missing_pickles(tmp_path: Path) -> None:
    path = tmp_path / "t.pkl"
    data = pickle.dumps(_frame_like())
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(DataError, match="truncated or corrupt pickle"):
        load_pickle(path)
    with pytest.raises(DataError, match="cannot read pickle"):
        load_pickle(tmp_path / "missing.pkl")


def test_numpy1_module_names_still_resolve(tmp_path: Path) -> None:
    """Pickles written under numpy 1.x name `numpy.core.multiarray`, renamed in numpy 2."""
    data = pickle.dumps(np.arange(3, dtype=np.int16), protocol=2)
    assert b"numpy._core.multiarray\n" in data  # GLOBAL opcode: newline-terminated names
    path = tmp_path / "np1.pkl"
    path.write_bytes(data.replace(b"numpy._core.multiarray\n", b"numpy.core.multiarray\n"))
    got = load_pickle(path)
    assert got.dtype == np.int16 and got.tolist() == [0, 1, 2]
