"""The stage DAG as stages/*.toml declare it: stage B follows stage A when B reads what A writes.

Paths are templates (`cache/<split>/targets.zarr`); a `<...>` part matches any name, a path ending
in `/` is a folder and matches everything under it. A leading `data/` (the default workspace) is
dropped so both spellings in the stage files compare equal.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass
from functools import cache
from pathlib import Path

from flowdrive_pipeline.errors import ConfigError
from flowdrive_pipeline.workspace import STAGES_DIR


@dataclass(frozen=True)
class StageDecl:
    name: str
    reads: tuple[str, ...]
    writes: tuple[str, ...]


def _normalise(path: str) -> list[str]:
    path = path.removeprefix("data/")
    parts = path.split("/")
    if path.endswith("/"):
        parts[-1] = "/"  # folder marker: matches anything below
    return parts


def _segment_pattern(segment: str) -> re.Pattern[str]:
    literal = re.split(r"<[^>]*>", segment)
    return re.compile(".+".join(re.escape(p) for p in literal) + r"\Z")


def _segments_match(a: str, b: str) -> bool:
    if a == b:
        return True
    concrete = [re.sub(r"<[^>]*>", "x", s) for s in (a, b)]
    return bool(_segment_pattern(a).match(concrete[1]) or _segment_pattern(b).match(concrete[0]))


def paths_overlap(read: str, write: str) -> bool:
    """True when the read template names (part of) what the write template produces."""
    r, w = _normalise(read), _normalise(write)
    for a, b in zip(r, w, strict=False):
        if "/" in (a, b):
            return True
        if not _segments_match(a, b):
            return False
    return len(r) == len(w)


@cache
def load_stages(stages_dir: Path = STAGES_DIR) -> dict[str, StageDecl]:
    stages = {}
    for path in sorted(stages_dir.glob("*.toml")):
        try:
            raw = tomllib.loads(path.read_text()).get("stage", {})
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{path}: invalid TOML ({exc})") from exc
        stages[path.stem] = StageDecl(path.stem, tuple(raw.get("reads", ())),
                                      tuple(raw.get("writes", ())))  # fmt: skip
    return stages


def upstream_stages(stages: dict[str, StageDecl]) -> dict[str, frozenset[str]]:
    """stage -> the stages whose outputs it reads directly."""
    return {
        name: frozenset(
            other.name for other in stages.values() if other.name != name
            and any(paths_overlap(r, w) for r in stage.reads for w in other.writes)
        )
        for name, stage in stages.items()
    }  # fmt: skip


def stage_order(stages: dict[str, StageDecl]) -> list[str]:
    """Stages in an order where every stage comes after those it reads from."""
    upstream = upstream_stages(stages)
    order: list[str] = []
    remaining = dict(upstream)
    while remaining:
        ready = sorted(n for n, ups in remaining.items() if ups <= set(order))
        if not ready:
            raise ConfigError(f"stages/*.toml: the stages {sorted(remaining)} read each other")
        order += ready
        for name in ready:
            del remaining[name]
    return order


def ancestors(stage: str, stages: dict[str, StageDecl]) -> frozenset[str]:
    """Every stage `stage` depends on, directly or not."""
    upstream = upstream_stages(stages)
    seen: set[str] = set()
    frontier = set(upstream.get(stage, ()))
    while frontier:
        name = frontier.pop()
        if name not in seen:
            seen.add(name)
            frontier |= upstream.get(name, set())
    return frozenset(seen)
