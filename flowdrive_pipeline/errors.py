"""User-facing errors: one line that names the file and the problem.

The CLI catches `FlowdriveError` and prints its message without a traceback; everything else is a
bug and keeps its traceback.
"""

from __future__ import annotations

from pathlib import Path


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
