"""The globals a pickle names, read from its opcodes (no class is imported or run).

    assert ("navsim.common.dataclasses", "Trajectory") in pickle_globals(data)
"""

from __future__ import annotations

import pickletools

import pytest

# our pickles name numpy 1's globals (for nuPlan's numpy 1.23) that numpy 2 resolves without
# a warning (navsim/numpy_pickle.py); one that warns fails a test that unpickles with pickle
numpy_1_names = pytest.mark.filterwarnings("error:numpy.core.*deprecated:DeprecationWarning")

_STRINGS = ("SHORT_BINUNICODE", "BINUNICODE", "UNICODE", "BINUNICODE8")


def pickle_globals(data: bytes) -> list[tuple[str, str]]:
    """(module, name) of every GLOBAL / STACK_GLOBAL; for STACK_GLOBAL, the two values pushed
    before it (strings, or memo references to strings)."""
    pushed: list[object] = []
    memo: dict[int, object] = {}
    out = []
    for op, arg, _ in pickletools.genops(data):
        if op.name in _STRINGS:
            pushed.append(arg)
        elif op.name == "MEMOIZE":
            memo[len(memo)] = pushed[-1] if pushed else None
        elif op.name in ("BINPUT", "LONG_BINPUT", "PUT"):
            memo[int(arg)] = pushed[-1] if pushed else None
        elif op.name in ("BINGET", "LONG_BINGET", "GET"):
            pushed.append(memo[int(arg)])
        elif op.name == "STACK_GLOBAL":
            out.append((pushed[-2], pushed[-1]))
            pushed.append(None)
        elif op.name == "GLOBAL":
            module, name = str(arg).split(" ", 1)
            out.append((module, name))
            pushed.append(None)
        elif op.name not in ("FRAME", "PROTO", "STOP"):
            pushed.append(None)
    return out
