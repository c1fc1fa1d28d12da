"""Shared fixtures: a temporary workspace per test, and one torch thread per test (the shared
2-core machine thrashes with more)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
import torch

from flowdrive_pipeline.workspace import Workspace

# hand-built straight-road scenes (road, build, score) for the metric and metric-cache tests
pytest_plugins = ["tests.worlds.fixtures"]


@pytest.fixture
def workspace(tmp_path: Path) -> Workspace:
    return Workspace.at(tmp_path / "data")


@pytest.fixture(autouse=True)
def one_torch_thread() -> Iterator[None]:
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
