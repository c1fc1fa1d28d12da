"""Pickles of numpy data that numpy 1.x and numpy 2 both load, without a warning.

    data = portable_dumps(frames)   # a log pickle; plain `pickle.loads` under numpy 1 or 2

numpy 2 renamed `numpy.core` to `numpy._core` and pickles under the new names: an array as
`numpy._core.multiarray._reconstruct` (any protocol) or, at protocol 5,
`numpy._core.numeric._frombuffer`; a numpy scalar as `numpy._core.multiarray.scalar`. numpy
1.x has no `numpy._core` (navsim v2.2 and nuplan-devkit pin 1.23.4, which has none; 1.26 has
stubs without `numeric`), so navsim cannot read such a pickle. numpy 1.x itself writes
`numpy.core.multiarray._reconstruct` / `scalar`, `numpy.ndarray` and `numpy.dtype` (plus
`numpy.core.numeric._frombuffer` at protocol 5), which numpy 2 still resolves:
`numpy/core/multiarray.py` keeps `_reconstruct` and `scalar` "to support old pickle files"
without a warning, while `numpy.core.numeric._frombuffer` raises a DeprecationWarning.

`PortablePickler` therefore writes every array through `ndarray.__reduce__` (the
`_reconstruct` form, at every protocol) and every `numpy._core.*` global under its
`numpy.core.*` name: the pickle names only `numpy.core.multiarray._reconstruct`,
`numpy.core.multiarray.scalar`, `numpy.ndarray` and `numpy.dtype`, which both load silently.
It is the pure-Python pickler (`pickle._Pickler`), the only one whose `save_global` can
write another name than the object's own `__module__`: about 10x slower than the C one, 0.5 s
for a 60-frame log (250 kB) on a busy core, against the tens of seconds its simulation takes.
"""

from __future__ import annotations

import copyreg
import io
import pickle
import types
from typing import Any

import numpy as np

_NUMPY_2, _NUMPY_1 = "numpy._core", "numpy.core"


class PortablePickler(pickle._Pickler):  # the pure-Python pickler lets us name globals
    """Arrays in numpy's protocol-independent form, numpy 2's helpers under numpy 1's names;
    everything else as pickle would. Subclasses name more globals in `renamed`."""

    # `ndarray.__reduce__`: `_reconstruct` + BUILD (version, shape, dtype, fortran, bytes),
    # never protocol 5's `_frombuffer` (exact ndarrays only: subclasses reduce as they do)
    dispatch_table = {**copyreg.dispatch_table, np.ndarray: np.ndarray.__reduce__}

    def __init__(self, file: io.BytesIO, protocol: int = pickle.HIGHEST_PROTOCOL) -> None:
        if protocol < 4:  # STACK_GLOBAL in save_global
            raise ValueError(f"portable pickles need protocol >= 4, not {protocol}")
        super().__init__(file, protocol=protocol)

    def _save_function(self, obj: types.FunctionType) -> None:
        self.save_global(obj)

    # the base dispatch table calls `_Pickler.save_global` itself for Python functions,
    # bypassing the override below; route them through it
    dispatch = {**pickle._Pickler.dispatch, types.FunctionType: _save_function}

    def renamed(self, obj: Any, name: str | None) -> tuple[str, str] | None:
        """(module, qualname) to write for the global `obj`, or None for its own."""
        module = getattr(obj, "__module__", None) or ""
        if module == _NUMPY_2 or module.startswith(_NUMPY_2 + "."):
            return _NUMPY_1 + module.removeprefix(_NUMPY_2), name or obj.__qualname__
        return None

    def save_global(self, obj: Any, name: str | None = None) -> None:
        target = self.renamed(obj, name)
        if target is None:
            super().save_global(obj, name)
            return
        module_name, qualname = target
        self.save(module_name)
        self.save(qualname)
        self.write(pickle.STACK_GLOBAL)
        self.memoize(obj)


def portable_dumps(obj: Any, protocol: int = pickle.HIGHEST_PROTOCOL) -> bytes:
    """The pickle bytes of `obj`, loadable by numpy 1.x and 2 (protocol >= 4)."""
    buffer = io.BytesIO()
    PortablePickler(buffer, protocol=protocol).dump(obj)
    return buffer.getvalue()
