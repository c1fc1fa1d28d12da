"""`flowdrive splits list` / `flowdrive splits show NAME`: which splits there are, what each
holds, and which of the files it needs are missing under the data root.

flowdrive splits list                                  # every split --split can name
flowdrive splits show navhard_two_stage --data-root ~/navsim_workspace/dataset
flowdrive splits show conf/my_filter.yaml
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from flowdrive_pipeline.cli_common import WorkspaceOption
from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.workspace import Workspace

if TYPE_CHECKING:  # navsim.splits imports numpy and shapely: not for `--help`
    from flowdrive_pipeline.navsim.splits import SplitSpec

splits_app = typer.Typer(help="The splits --split can name, and what each needs on disk.",
                         no_args_is_help=True)  # fmt: skip


@dataclass(frozen=True)
class Missing:
    """What a split needs that is not under the data root (file counts; first examples)."""

    items: tuple[str, ...]
    total: int

    def describe(self) -> str:
        if not self.total:
            return "nothing missing"
        more = f" (+{self.total - len(self.items)} more)" if self.total > len(self.items) else ""
        return f"{self.total} missing: " + ", ".join(self.items) + more


def missing_files(workspace: Workspace, spec: SplitSpec, limit: int = 5) -> Missing:
    """Logs, sensor folders, maps root and synthetic pickles of `spec` that are not on disk
    (the logs' scenes and tokens are checked when a stage reads them)."""
    needed = [workspace.logs_dir(spec.data_split), workspace.sensor_blobs_dir(spec.data_split),
              workspace.raw_maps / "nuplan-maps-v1.0.json"]  # fmt: skip
    needed += [workspace.logs_dir(spec.data_split) / f"{log}.pkl" for log in spec.logs or ()]
    if spec.loads_synthetic and spec.synthetic_scenes is not None:
        folder = workspace.synthetic_scenes_dir(spec.synthetic_scenes)
        needed += [folder, workspace.sensor_blobs_dir(spec.synthetic_scenes)]
        tokens = spec.synthetic_scene_tokens or spec.synthetic_tokens
        needed += [folder / f"{token}.pkl" for token in dict.fromkeys(tokens)]
    absent = [str(path) for path in needed if not path.exists()]
    return Missing(tuple(absent[:limit]), len(absent))


def _count(values: tuple[str, ...] | None) -> str:
    return "all" if values is None else str(len(values))


def summary_row(workspace: Workspace, name: str, path: Path) -> str:
    """One markdown row of `splits list`."""
    try:
        from flowdrive_pipeline.navsim.splits import load_split

        spec = load_split(str(path), workspace)
    except DataError as exc:
        return f"| {name} | error: {exc.problem} | | | | | | {path} |"
    synthetic = len(spec.synthetic_scene_tokens or spec.synthetic_tokens)
    return (f"| {name} | {spec.data_split} | {_count(spec.logs)} | {_count(spec.tokens)} | "
            f"{synthetic} | {spec.groups} | {missing_files(workspace, spec).total} | {path} |")


@splits_app.command("list")
def list_splits(workspace: WorkspaceOption = Path("data")) -> None:
    """Every split --split can name: its data split, logs, tokens, synthetic tokens, groups,
    how many of its files are missing under the data root, and the file defining it."""
    from flowdrive_pipeline.navsim.splits import split_sources

    ws = Workspace.at(workspace)
    typer.echo(f"data root {ws.raw}, maps root {ws.raw_maps}")
    typer.echo("| split | data split | logs | tokens | synthetic | groups | missing | file |")
    typer.echo("|---|---|---|---|---|---|---|---|")
    for name, path in split_sources(ws).items():
        typer.echo(summary_row(ws, name, path))


@splits_app.command("show")
def show_split(
    name: Annotated[str, typer.Argument(help="Split name or a split file (.toml, .yaml).")],
    workspace: WorkspaceOption = Path("data"),
) -> None:
    """One split: where it is defined, its scene filter, and the files missing for it."""
    from flowdrive_pipeline.navsim.splits import load_split

    ws = Workspace.at(workspace)
    spec = load_split(name, ws)
    frames = (f"{spec.num_history_frames} history + {spec.num_future_frames} future, interval "
              f"{'non-overlapping' if spec.frame_interval is None else spec.frame_interval}")
    lines = [
        f"split {spec.name}: {spec.source or 'built in'}",
        f"  data split      {spec.data_split} ({ws.logs_dir(spec.data_split)})",
        f"  frames          {frames}; has_route {spec.has_route}; max_scenes {spec.max_scenes}",
        f"  logs            {_count(spec.logs)}",
        f"  tokens          {_count(spec.tokens)}",
        f"  synthetic       {len(spec.synthetic_scene_tokens or spec.synthetic_tokens)} tokens"
        + (f" in {ws.synthetic_scenes_dir(spec.synthetic_scenes)}"
           if spec.loads_synthetic and spec.synthetic_scenes else ""),
        f"  groups          {spec.groups} (two-stage: {spec.is_two_stage})",
    ]  # fmt: skip
    missing = missing_files(ws, spec, limit=20)
    lines.append(f"  missing files   {missing.describe()}")
    typer.echo("\n".join(lines))
