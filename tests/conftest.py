"""Shared fixtures: a temporary workspace per test."""

from __future__ import annotations

from pathlib import Path

import pytest

from flowdrive_pipeline.workspace import Workspace


@pytest.fixture
def workspace(tmp_path: Path) -> Workspace:
    return Workspace.at(tmp_path / "data")
