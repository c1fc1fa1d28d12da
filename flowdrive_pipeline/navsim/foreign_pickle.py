"""Pickles that unpickle into navsim's and nuPlan's own classes, written without importing them.

    data = foreign_dumps(obj, NAMES, protocol=4)   # NAMES: {stand-in class: (module, qualname)}
    obj = foreign_loads(data, NAMES, path)         # restricted: the stand-ins come back

A pickle names each class by (module, qualname). What it stores for an instance is decided by
the class: for a plain class or dataclass, NEWOBJ(cls) then BUILD with its `__dict__`; for a
class with `__slots__` and no `__dict__`, BUILD with `(None, {slot: value})` (slots collected
along the MRO, `copyreg._slotnames`); for an Enum member, REDUCE `cls(value)`. So a stand-in
with the same attribute (or slot) names and values as the foreign class, written under the
foreign class's name, gives the bytes pickle gives for the foreign object itself, and
`pickle.load` where navsim / nuPlan are installed rebuilds their real objects (no `__init__`
runs: a stand-in must hold what the foreign `__init__` would have left, e.g. sorted lists).
The pure-Python pickler (`pickle._Pickler`) lets us choose the name written for a class
(`save_global`); the C pickler does not.

Arrays and numpy scalars are written as navsim/numpy_pickle.py writes them, under numpy 1's
names (`numpy.core.multiarray._reconstruct`): nuPlan pins numpy 1.23.4, which has no
`numpy._core`, and numpy 2 loads those names without a warning.
Reading goes through the project's restricted unpickler (navsim/safe_pickle.py): builtins,
numpy and exactly the foreign names given, mapped back to the stand-ins.
"""

from __future__ import annotations

import io
import pickle
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from flowdrive_pipeline.navsim.numpy_pickle import PortablePickler
from flowdrive_pipeline.navsim.safe_pickle import loads_restricted

# {stand-in class: (foreign module, foreign qualname)}
ForeignNames = Mapping[type, tuple[str, str]]


class ByValue:
    """Mixin for stand-in Enums: pickled as `cls(value)`, as Python pickles nuPlan's Enums
    (`Enum.__reduce_ex__`), whatever this Python's own Enum pickling does."""

    def __reduce_ex__(self, protocol: int) -> tuple[type, tuple[Any]]:
        return type(self), (self.value,)  # type: ignore[attr-defined]


class ForeignPickler(PortablePickler):
    """Writes the stand-in classes under their foreign names, and numpy as PortablePickler
    does (numpy 1's names); everything else as pickle would."""

    def __init__(self, file: io.BytesIO, names: ForeignNames, protocol: int) -> None:
        super().__init__(file, protocol=protocol)
        self._names = names

    def renamed(self, obj: Any, name: str | None) -> tuple[str, str] | None:
        return self._names.get(obj) or super().renamed(obj, name)


def foreign_dumps(obj: Any, names: ForeignNames, protocol: int = pickle.HIGHEST_PROTOCOL) -> bytes:
    """The pickle bytes of `obj`, stand-ins named as their foreign classes."""
    buffer = io.BytesIO()
    ForeignPickler(buffer, names, protocol).dump(obj)
    return buffer.getvalue()


def foreign_classes(names: ForeignNames) -> dict[tuple[str, str], type]:
    """{(foreign module, qualname): stand-in}: the extra globals a restricted read allows."""
    return {target: cls for cls, target in names.items()}


def foreign_loads(data: bytes, names: ForeignNames, path: str | Path = "<bytes>") -> Any:
    """Unpickle without navsim: the foreign names become the stand-ins, any other global
    outside the restricted allow-list raises DataError(path, ...)."""
    return loads_restricted(data, path, extra=foreign_classes(names))
