"""Pickles numpy 1.x and numpy 2 both load (navsim/numpy_pickle.py)."""

from __future__ import annotations

import pickle
import warnings

import numpy as np
import pytest

from flowdrive_pipeline.navsim.numpy_pickle import portable_dumps
from flowdrive_pipeline.navsim.safe_pickle import loads_restricted
from tests.navsim.pickle_globals import pickle_globals

# what numpy 1.x writes for arrays, dtypes and scalars, and numpy 2 loads without a warning
NUMPY_1_GLOBALS = {
    ("numpy.core.multiarray", "_reconstruct"), ("numpy.core.multiarray", "scalar"),
    ("numpy", "ndarray"), ("numpy", "dtype"),
}  # fmt: skip


def _frame() -> dict:
    """The value kinds of an OpenScene frame dict: float, object and string arrays, a
    Fortran-ordered and an empty array, numpy scalars inside lists, nested dicts."""
    return {
        "ego2global": np.arange(16.0).reshape(4, 4),
        "anns": {
            "gt_boxes": np.zeros((0, 7)),
            "gt_names": np.array(["vehicle", "pedestrian"], dtype=object),
            "track_tokens": ["a1", "b2"],
        },
        "lidar2ego": np.asfortranarray(np.eye(3, dtype=np.float32)),
        "labels": np.array(["car", "bus"]),
        "ego_dynamic_state": [np.float64(4.5), np.int64(2), 0.5],
        "token": "0123456789abcdef",
    }


def _assert_equal(a: object, b: object) -> None:
    assert type(a) is type(b)
    if isinstance(a, dict):
        assert a.keys() == b.keys()  # type: ignore[attr-defined]
        for key in a:
            _assert_equal(a[key], b[key])  # type: ignore[index]
    elif isinstance(a, list | tuple):
        assert len(a) == len(b)  # type: ignore[arg-type]
        for x, y in zip(a, b, strict=True):  # type: ignore[call-overload]
            _assert_equal(x, y)
    elif isinstance(a, np.ndarray):
        assert (a.dtype, a.shape) == (b.dtype, b.shape)  # type: ignore[attr-defined]
        assert a.flags.f_contiguous == b.flags.f_contiguous  # type: ignore[attr-defined]
        np.testing.assert_array_equal(a, b)  # type: ignore[arg-type]
    else:
        assert a == b


@pytest.mark.parametrize("protocol", [4, 5])
def test_names_only_what_numpy_1_writes(protocol: int) -> None:
    """No `numpy._core` (numpy 2's names, which numpy 1.x lacks) and no protocol-5
    `_frombuffer` (numpy 2 loads `numpy.core.numeric._frombuffer` with a warning)."""
    data = portable_dumps([_frame(), _frame()], protocol=protocol)
    assert set(pickle_globals(data)) == NUMPY_1_GLOBALS
    assert b"numpy._core" not in data and b"_frombuffer" not in data
    assert b"numpy._core" in pickle.dumps(_frame(), protocol=protocol)  # what we avoid


def test_loads_back_equal_without_a_warning() -> None:
    frames = [_frame(), _frame()]
    data = portable_dumps(frames)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy 2's DeprecationWarning for numpy.core names
        _assert_equal(pickle.loads(data), frames)
        _assert_equal(loads_restricted(data), frames)


def test_protocols_below_4_are_refused() -> None:
    with pytest.raises(ValueError, match="protocol >= 4"):
        portable_dumps([1.0], protocol=3)
