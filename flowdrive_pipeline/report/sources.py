"""Where a run's per-token scores come from, and the provenance every report output carries.

Score sources are a registry so another evaluation (e.g. navsim's two-stage EPDMS) adds one entry
and a table picks it with `source = "<name>"` in tables.toml; the default is the one-stage
evaluation parquet of DESIGN.md.
"""

from __future__ import annotations

import subprocess
from collections.abc import Callable
from pathlib import Path

from flowdrive_pipeline.errors import ConfigError, DataError
from flowdrive_pipeline.manifest import read_manifest
from flowdrive_pipeline.metrics.stage import metric_cache_fingerprint, scored_metric_cache
from flowdrive_pipeline.report.stats import TokenScores, load_token_scores
from flowdrive_pipeline.workspace import REPO_ROOT, Workspace

# name -> (workspace, run, split) -> the file the scores are read from
ScorePath = Callable[[Workspace, str, str], Path]
ScoreLoader = Callable[[Path], TokenScores]


def one_stage_path(ws: Workspace, run: str, split: str) -> Path:
    return ws.run(run).eval_table(split)


SCORE_SOURCES: dict[str, tuple[ScorePath, ScoreLoader]] = {
    "eval": (one_stage_path, load_token_scores),
}


def score_path(source: str, ws: Workspace, run: str, split: str) -> Path:
    if source not in SCORE_SOURCES:
        raise ConfigError(f"unknown score source {source!r}; known: {sorted(SCORE_SOURCES)}")
    return SCORE_SOURCES[source][0](ws, run, split)


def load_scores(source: str, ws: Workspace, run: str, split: str) -> TokenScores | None:
    """The run's per-token scores, or None when it has not been evaluated on the split."""
    path = score_path(source, ws, run, split)
    if not path.exists():
        return None
    check_scored_on_this_world(ws, run, split, path)
    return SCORE_SOURCES[source][1](path)


def check_scored_on_this_world(ws: Workspace, run: str, split: str, path: Path) -> None:
    """Scores made with another metric cache of the split than today's are another world's
    numbers (the world was synthesised or curated again since): refuse to report them."""
    used = scored_metric_cache(ws.run(run).eval_dir, split)
    if used is None:  # results of another evaluation (two-stage), or from before the record
        return
    now = metric_cache_fingerprint(ws.metric_cache_dir(split))
    if used != now:
        raise DataError(path, f"scored on metric cache {used}, but {split}'s is {now} now (the "
                              "world was rebuilt): rerun `flowdrive evaluate` for this run")


def git_commit() -> str:
    try:
        out = subprocess.run(["git", "-C", str(REPO_ROOT), "rev-parse", "--short=12", "HEAD"],
                             capture_output=True, text=True, timeout=10, check=True)  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    dirty = subprocess.run(["git", "-C", str(REPO_ROOT), "status", "--porcelain", "-uno"],
                           capture_output=True, text=True, timeout=10)  # fmt: skip
    return out.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


def world_fingerprint(ws: Workspace) -> str:
    """The fingerprint of raw/manifest.json (the world every number was computed on)."""
    manifest = read_manifest(ws.raw) if (ws.raw / "manifest.json").exists() else None
    return manifest.fingerprint if manifest else "unknown (no raw/manifest.json)"


def provenance(ws: Workspace, split: str, seeds: list[int], runs: list[str]) -> dict[str, str]:
    return {
        "commit": git_commit(),
        "world": world_fingerprint(ws),
        "split": split,
        "seeds": " ".join(str(s) for s in seeds) or "-",
        "runs": " ".join(runs),
    }
