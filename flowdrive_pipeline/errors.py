"""User-facing errors: one line that names the file and the problem.

The CLI (`cli.main`) prints a `FlowdriveError`, or an expected error of the environment or of a
file format (`expected_error_message`: permissions, a full or read-only disk, a file that is not
parquet, a refused pickle), as one line and exits 2; everything else is a bug and keeps its
traceback (`--debug` shows the traceback of every error).
"""

from __future__ import annotations

import errno
import pickle
from pathlib import Path

EXIT_USER_ERROR = 2
# errno values that mean "the environment is wrong", with the hint the one-line message carries.
_OS_HINTS = {
    errno.EACCES: "is the workspace writable by you?",
    errno.EPERM: "is the workspace writable by you?",
    errno.EROFS: "the file system is read-only",
    errno.ENOSPC: "the disk is full",
    errno.EDQUOT: "the disk quota is exceeded",
}


class FlowdriveError(Exception):
    """An error caused by input or configuration, reported to the user in one line."""


class DataError(FlowdriveError):
    """A file on disk is missing, malformed or unsafe."""

    def __init__(self, path: str | Path, problem: str) -> None:
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class ConfigError(FlowdriveError):
    """A stage configuration is invalid; raised by `validate()` before any work starts."""


class StageFailed(FlowdriveError):
    """Too many work items of a stage failed (above its configured failure rate)."""


class StoreLocked(FlowdriveError):
    """Another flowdrive process is writing the same artifact folder."""


def os_error_message(exc: OSError) -> str:
    """`<file>: <strerror>` (+ a hint for permissions, read-only or full disks)."""
    where = exc.filename if exc.filename is not None else ""
    if exc.filename2 is not None:
        where = f"{where} -> {exc.filename2}"
    problem = exc.strerror or str(exc) or type(exc).__name__
    hint = _OS_HINTS.get(exc.errno or 0)
    text = f"{where}: {problem}" if where else problem
    return f"{text} ({hint})" if hint else text


def expected_error_message(exc: BaseException) -> str | None:
    """The one-line message of an expected (non-bug) error, or None for a bug."""
    if isinstance(exc, FlowdriveError):
        return str(exc)
    if isinstance(exc, OSError):
        return os_error_message(exc)
    if isinstance(exc, pickle.UnpicklingError):
        return f"refused to unpickle: {_first_line(exc)}"
    try:
        import pyarrow as pa
    except ImportError:  # pragma: no cover - pyarrow is a dependency
        return None
    if isinstance(exc, pa.ArrowException):  # ArrowInvalid, ArrowIOError: not a parquet file etc.
        return f"unreadable table: {_first_line(exc)}"
    return None


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__
