"""Scenario tags per scene: `raw/scenarios.parquet` (`token` string, `tags` list of strings).

    tags = read_scenario_tags(workspace)      # {"a1b2...": ["cut_in", "turn"], ...}; {} if absent

`flowdrive synth` writes the file beside the splits (tags from each scene's logged 4 s future,
`synth/output/tags.py`). Real NAVSIM data has no such file: the reader then returns an empty
mapping, so evaluation and reports can group by tag where tags exist and skip it where they do
not.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from flowdrive_pipeline import atomic
from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.workspace import Workspace

SCENARIOS_FILE = "scenarios.parquet"


def scenario_tags_path(workspace: Workspace) -> Path:
    return workspace.raw / SCENARIOS_FILE


def write_scenario_tags(workspace: Workspace, tags: Mapping[str, Sequence[str]]) -> Path:
    """Write token -> tags (sorted by token) atomically; returns the path."""
    import pyarrow as pa

    tokens = sorted(tags)
    table = pa.table(
        {
            "token": pa.array(tokens, type=pa.string()),
            "tags": pa.array([list(tags[t]) for t in tokens], type=pa.list_(pa.string())),
        }
    )
    path = scenario_tags_path(workspace)
    atomic.write_parquet(path, table)
    return path


def read_scenario_tags(workspace: Workspace) -> dict[str, list[str]]:
    """token -> tags of every tagged scene; {} when the world has no scenarios file."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = scenario_tags_path(workspace)
    if not path.exists():
        return {}
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowException) as err:
        raise DataError(path, f"unreadable scenario tags ({err})") from err
    missing = {"token", "tags"} - set(table.column_names)
    if missing:
        raise DataError(path, f"scenario tags lack column(s) {sorted(missing)}")
    tokens = table.column("token").to_pylist()
    tags = table.column("tags").to_pylist()
    if any(not isinstance(t, str) for t in tokens) or any(not isinstance(g, list) for g in tags):
        raise DataError(path, "scenario tags need a string `token` and a list `tags` per row")
    return {tok: [str(x) for x in tg] for tok, tg in zip(tokens, tags, strict=True)}


def scenes_with_tag(tags: Mapping[str, Sequence[str]], tag: str) -> list[str]:
    """Tokens carrying `tag`, sorted."""
    return sorted(tok for tok, tg in tags.items() if tag in tg)
