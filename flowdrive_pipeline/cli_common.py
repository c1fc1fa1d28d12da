"""Options shared by every `flowdrive` command, so each stage's CLI reads the same."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

WorkspaceOption = Annotated[
    Path, typer.Option("--workspace", "-w", help="Workspace root (raw data and every artifact).")
]
BackendOption = Annotated[
    str, typer.Option("--backend", help="process (local pool), serial, or ray.")
]
RayAddressOption = Annotated[
    str | None, typer.Option("--address", help="Ray cluster address for --backend ray.")
]
WorkersOption = Annotated[
    int | None, typer.Option("--workers", help="Worker processes (default: all cores).")
]
SplitOption = Annotated[
    str, typer.Option("--split", help="Split manifest name under manifests/splits/.")
]


def per_scene_summary(label: str, counts: dict[str, int], computed: int, folder: Path) -> str:
    """The closing line of a per-scene stage (cache, fields): valid/total, computed, failed."""
    return (f"{label}: {counts['valid']}/{counts['scenes']} valid, {computed} computed, "
            f"{counts['failed']} failed -> {folder}")  # fmt: skip
