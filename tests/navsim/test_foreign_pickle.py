"""Stand-ins pickled under foreign class names (navsim/foreign_pickle.py)."""

from __future__ import annotations

import enum
import io
import pickle

import numpy as np
import pytest

from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.navsim.foreign_pickle import ByValue, foreign_dumps, foreign_loads
from tests.navsim.pickle_globals import numpy_1_names, pickle_globals


class Base:
    __slots__ = ("x",)


class Slotted(Base):
    __slots__ = ("y",)


class Plain:
    def __init__(self) -> None:
        self.b, self.a = 2, np.arange(3.0)


class Kind(ByValue, enum.Enum):
    ONE = 1
    TWO = 2


NAMES = {Slotted: ("far.mod", "Slotted"), Plain: ("far.mod", "Plain"), Kind: ("far.kinds", "Kind")}


def _slotted() -> Slotted:
    obj = Slotted()
    obj.x, obj.y = 1.5, "why"
    return obj


@numpy_1_names
def test_names_and_states_are_the_foreign_classes_defaults() -> None:
    """BUILD gets `__dict__` (plain) or (None, {slot: value}) along the MRO (slotted); an Enum
    member is REDUCE cls(value)."""
    seen: dict[str, object] = {}

    class Recorder:
        def __setstate__(self, state: object) -> None:
            seen[type(self).__name__] = state

    def kind(value: int) -> tuple[str, int]:
        return ("Kind", value)

    classes = {("far.mod", "Slotted"): type("Slotted", (Recorder,), {}),
               ("far.mod", "Plain"): type("Plain", (Recorder,), {}), ("far.kinds", "Kind"): kind}

    class Loader(pickle.Unpickler):
        def find_class(self, module: str, name: str):  # noqa: ANN202
            return classes.get((module, name)) or super().find_class(module, name)

    data = foreign_dumps([_slotted(), Plain(), Kind.TWO], NAMES, protocol=5)
    assert set(pickle_globals(data)) >= set(NAMES.values())
    assert all(not m.startswith(("numpy._core", "tests")) for m, _ in pickle_globals(data))
    loaded = Loader(io.BytesIO(data)).load()
    assert loaded[2] == ("Kind", 2)
    assert seen["Slotted"] == (None, {"y": "why", "x": 1.5})
    assert list(seen["Plain"]) == ["b", "a"]  # type: ignore[call-overload]


def test_restricted_round_trip_and_refusals() -> None:
    back = foreign_loads(foreign_dumps([_slotted(), Plain(), Kind.ONE], NAMES), NAMES)
    assert (back[0].x, back[0].y, back[2]) == (1.5, "why", Kind.ONE)
    np.testing.assert_array_equal(back[1].a, [0.0, 1.0, 2.0])
    with pytest.raises(DataError, match="forbidden pickle global far.mod.Plain"):
        foreign_loads(foreign_dumps(Plain(), NAMES), {Slotted: NAMES[Slotted]}, "x.pkl")
    with pytest.raises(ValueError, match="protocol >= 4"):
        foreign_dumps(Plain(), NAMES, protocol=3)
