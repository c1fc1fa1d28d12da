"""Options shared by every `flowdrive` command, so each stage's CLI reads the same."""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Annotated, Any

import typer

from flowdrive_pipeline.config import stage_defaults


def stage_option(stage: str, name: str, help: str, *decls: str) -> Any:
    """A `typer.Option` for the parameter `name` of `stages/<stage>.toml`, whose `--help` shows
    the default resolved from that file (the typer default stays None = not given)."""
    defaults = stage_defaults(stage)
    if name not in defaults:
        return typer.Option(*decls, help=help)
    return typer.Option(*decls, help=f"{help} (default: {_shown(defaults[name])})",
                        show_default=False)  # fmt: skip


def stage_options(stage: str) -> Callable[..., Any]:
    """`stage_option` bound to one stage: `option = stage_options("cache")`, then
    `shard_size: Annotated[int | None, option("shard_size", "Samples per shard file.")] = None`;
    the parameter named like the config field is picked up by `config.config_from_flags`."""
    return partial(stage_option, stage)


def _shown(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value) if value == "" else str(value)


def runner_options(stage: str) -> tuple[Any, Any, Any, Any]:
    """The option types of the shared runner flags of `stage` (runner.RunnerConfig):
    --backend, --workers, --address, --max-failure-rate; parameters named like the fields."""
    return (
        Annotated[str | None, stage_option(stage, "backend", "process, serial or ray.",
                                           "--backend")],
        Annotated[int | None, stage_option(stage, "workers", "Worker processes (0: all cores).",
                                           "--workers")],
        Annotated[str | None, stage_option(stage, "ray_address",
                                           "Ray cluster address for --backend ray.", "--address")],
        Annotated[float | None, stage_option(stage, "max_failure_rate",
                                             "Fail the stage above this share of failed items.",
                                             "--max-failure-rate")],
    )  # fmt: skip


WorkspaceOption = Annotated[
    Path, typer.Option("--workspace", "-w", help="Workspace root (raw data and every artifact).")
]


def per_scene_summary(label: str, counts: dict[str, int], computed: int, folder: Path) -> str:
    """The closing line of a per-scene stage (cache, fields): valid/total, computed, failed."""
    return (f"{label}: {counts['valid']}/{counts['scenes']} valid, {computed} computed, "
            f"{counts['failed']} failed -> {folder}")  # fmt: skip
