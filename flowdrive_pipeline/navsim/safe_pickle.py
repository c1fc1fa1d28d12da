"""Restricted unpickling for OpenScene / NAVSIM log pickles (DESIGN.md "Security").

    frames = load_pickle(path)   # builtin containers, scalars and numpy arrays only

A pickle names the callables it wants run at load time (`find_class`); a malicious log could
name `os.system`. Only the globals needed to rebuild containers, numpy arrays, dtypes and numpy
scalars are resolved; any other global raises DataError before it is called.
"""

from __future__ import annotations

import _compat_pickle
import importlib
import io
import pickle
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from flowdrive_pipeline.errors import DataError

# (module, name) pairs a log pickle may reference.
_ALLOWED_BUILTINS = frozenset({
    "dict", "list", "tuple", "set", "frozenset", "str", "bytes", "bytearray", "int", "float",
    "complex", "bool", "slice", "range",
})
_NUMPY_SCALAR_TYPES = frozenset({
    "bool_", "int8", "int16", "int32", "int64", "uint8", "uint16", "uint32", "uint64",
    "float16", "float32", "float64", "longdouble", "complex64", "complex128", "str_", "bytes_",
})
_ALLOWED_GLOBALS = frozenset(
    {("builtins", name) for name in _ALLOWED_BUILTINS}
    | {("numpy", name) for name in _NUMPY_SCALAR_TYPES | {"ndarray", "dtype"}}
    | {
        (module, name)
        for module in ("numpy.core.multiarray", "numpy._core.multiarray")
        for name in ("_reconstruct", "scalar")
    }
    | {("numpy.core.numeric", "_frombuffer"), ("numpy._core.numeric", "_frombuffer")}
    | {("numpy.dtypes", f"{kind}DType") for kind in (
        "Bool", "Int8", "Int16", "Int32", "Int64", "UInt8", "UInt16", "UInt32", "UInt64",
        "Float16", "Float32", "Float64", "Str", "Bytes", "Object",
    )}
    | {("collections", "OrderedDict"), ("collections", "defaultdict"), ("collections", "deque")}
    # protocol-2 pickles of bytes (numpy array buffers) call `_codecs.encode(text, "latin1")`
    | {("_codecs", "encode")}
)
# Errors a corrupt or truncated pickle raises while being parsed.
_CORRUPT_PICKLE_ERRORS = (
    pickle.UnpicklingError, EOFError, ValueError, TypeError, IndexError, KeyError,
    AttributeError, UnicodeDecodeError, OverflowError,
)


class _ForbiddenGlobal(pickle.UnpicklingError):
    pass


class RestrictedUnpickler(pickle.Unpickler):
    """`pickle.Unpickler` that resolves only `_ALLOWED_GLOBALS`, plus `extra`: foreign class
    names mapped to local stand-ins (navsim/foreign_pickle.py)."""

    def __init__(self, file: io.BytesIO, extra: Mapping[tuple[str, str], Any] | None = None):
        super().__init__(file)
        self._extra = dict(extra or {})

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in self._extra:
            return self._extra[module, name]
        # Python 2 names (`__builtin__.set` in protocol-2 pickles), mapped as pickle's own
        # find_class does; the mapped name is what the allow-list checks.
        module, name = _compat_pickle.NAME_MAPPING.get((module, name), (module, name))
        module = _compat_pickle.IMPORT_MAPPING.get(module, module)
        if (module, name) not in _ALLOWED_GLOBALS:
            raise _ForbiddenGlobal(f"forbidden pickle global {module}.{name}")
        # numpy 2 renamed numpy.core to numpy._core; old pickles still name the former.
        if module.startswith("numpy.core."):
            module = "numpy._core." + module.removeprefix("numpy.core.")
        try:
            return getattr(importlib.import_module(module), name)
        except (ImportError, AttributeError):
            if module.startswith("numpy._core."):  # numpy 1.x: only numpy.core exists
                legacy = "numpy.core." + module.removeprefix("numpy._core.")
                return getattr(importlib.import_module(legacy), name)
            raise


def loads_restricted(
    data: bytes, path: str | Path = "<bytes>", extra: Mapping[tuple[str, str], Any] | None = None
) -> Any:
    """Unpickle `data` with the allow-list (and `extra`, see RestrictedUnpickler);
    DataError(path, ...) on forbidden globals or damage."""
    try:
        return RestrictedUnpickler(io.BytesIO(data), extra).load()
    except _ForbiddenGlobal as exc:
        raise DataError(path, str(exc)) from None
    except _CORRUPT_PICKLE_ERRORS as exc:
        problem = f"truncated or corrupt pickle ({type(exc).__name__}: {exc})"
        raise DataError(path, problem) from None


def load_pickle(path: str | Path, extra: Mapping[tuple[str, str], Any] | None = None) -> Any:
    """Read and safely unpickle one file."""
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise DataError(path, f"cannot read pickle ({exc.strerror})") from None
    return loads_restricted(data, path, extra)
