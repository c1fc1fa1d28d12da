"""`flowdrive evaluate` and `flowdrive score-vocab`: NAVSIM v2 EPDMS on a cached split.

flowdrive evaluate --agent human --split navtest          # data/runs/human/eval/navtest.*
flowdrive evaluate --run tiny --split navtest      # runs/tiny/predictions/navtest.parquet
flowdrive evaluate --predictions data/runs/X/predictions/navtest.parquet   # -> data/runs/X/eval/
flowdrive evaluate --predictions elsewhere/p.parquet   # -> data/eval/p-<hash>/navtest.*
flowdrive evaluate --run tiny --out data/eval/tiny-check --strict   # exit 2 on any invalid row
flowdrive score-vocab --split navtrain --anchors data/anchors/k8192/anchors.npy --out vocab.parquet
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from flowdrive_pipeline.cli_common import RayAddressOption, WorkersOption, WorkspaceOption
from flowdrive_pipeline.config import load_stage_config
from flowdrive_pipeline.errors import ConfigError, StageFailed
from flowdrive_pipeline.metric_cache.cache import MetricCacheStore
from flowdrive_pipeline.metric_cache.split import build_split_metric_cache
from flowdrive_pipeline.metrics.agents import AGENTS, write_agent_predictions
from flowdrive_pipeline.metrics.evaluate import (
    EvaluateConfig,
    evaluate_predictions,
    results_location,
)
from flowdrive_pipeline.metrics.vocab import score_vocabulary
from flowdrive_pipeline.workspace import Workspace


def resolve_predictions(
    ws: Workspace, split: str, predictions: Path | None, run: str | None, agent: str | None
) -> Path:
    """Exactly one of --predictions / --run / --agent; an agent's predictions are written first."""
    given = [x for x in (predictions, run, agent) if x is not None]
    if len(given) != 1:
        raise ConfigError("evaluate: give exactly one of --predictions, --run, --agent")
    if predictions is not None:
        return Path(predictions)
    if run is not None:
        return ws.run_dir(run) / "predictions" / f"{split}.parquet"
    if agent not in AGENTS:
        raise ConfigError(f"evaluate: --agent must be one of {', '.join(AGENTS)}")
    path = ws.run_dir(agent) / "predictions" / f"{split}.parquet"
    write_agent_predictions(agent, MetricCacheStore(ws.metric_cache_dir(split)).load_all(), path)
    return path


def evaluate(
    split: Annotated[str, typer.Option("--split", help="Cached split to score.")] = "navtest",
    workspace: WorkspaceOption = Workspace.at().root,
    predictions: Annotated[Path | None, typer.Option(help="A predictions parquet.")] = None,
    run: Annotated[
        str | None, typer.Option(help="Score data/runs/<run>/predictions/<split>.parquet.")
    ] = None,
    agent: Annotated[
        str | None, typer.Option(help="Baseline agent: human | constant-velocity.")
    ] = None,
    backend: Annotated[str | None, typer.Option(help="process, serial or ray.")] = None,
    workers: WorkersOption = None,
    address: RayAddressOption = None,
    build_metric_cache: Annotated[
        bool,
        typer.Option(
            "--build-metric-cache",
            help="If the split has no metric cache yet, build it from raw/ first (no features).",
        ),
    ] = False,
    no_human_filter: Annotated[
        bool,
        typer.Option("--no-human-filter", help="Disable navsim's human false-positive filter."),
    ] = False,
    out: Annotated[
        Path | None,
        typer.Option(help="Results folder (default: the run's eval/, else "
                          "<workspace>/eval/<predictions name>-<hash>/)."),
    ] = None,
    strict: Annotated[
        bool, typer.Option("--strict", help="Exit 2 when any row is invalid (missing, bad).")
    ] = False,
) -> None:
    """EPDMS per token (9 sub-metrics) -> eval/<split>.parquet, .csv, _summary.json."""
    ws = Workspace.at(workspace)
    config = load_stage_config(
        EvaluateConfig,
        "evaluate",
        {
            "backend": backend,
            "workers": workers,
            "ray_address": address,
            "human_filter": False if no_human_filter else None,
        },
    )
    if build_metric_cache and not MetricCacheStore(ws.metric_cache_dir(split)).tokens():
        count = build_split_metric_cache(ws, split, config.backend, config.workers or None)
        typer.echo(f"metric cache {split}: {count} scenes -> {ws.metric_cache_dir(split)}")
    path = resolve_predictions(ws, split, predictions, run, agent)
    eval_dir, base = results_location(ws.root, split, path, out)
    summary = evaluate_predictions(ws.metric_cache_dir(split), path, eval_dir, split, config, base)
    state = "up to date" if summary.get("skipped") else "scored"
    typer.echo(f"evaluate {split}: {headline(summary)} ({state}) -> {eval_dir}")
    if not summary.get("skipped"):
        means = summary["means"]
        typer.echo("  " + "  ".join(f"{k.upper()} {means[k]:.3f}" for k in
                                    ("nc", "dac", "ddc", "tlc", "ep", "ttc", "lk", "hc", "ec")))
    if summary["num_invalid"]:
        typer.echo(f"  invalid rows: {summary['invalid_reasons']}")
    if strict and summary["num_invalid"]:
        raise StageFailed(f"evaluate {split} --strict: {summary['num_invalid']} of "
                          f"{summary['num_rows']} rows invalid ({summary['invalid_reasons']}) "
                          f"-> {eval_dir}")


def headline(summary: dict) -> str:
    """EPDMS with invalid rows as 0 (the comparable number) beside the valid-only mean."""
    return (f"EPDMS {summary['epdms_invalid_as_zero']:.4f} (invalid rows as 0), "
            f"{summary['epdms']:.4f} over the {summary['num_valid']}/{summary['num_rows']} "
            "valid rows")


def score_vocab(
    anchors: Annotated[
        Path, typer.Option(help="(K, 8, 2) or (K, 8, 3) .npy trajectories, ego frame.")
    ],
    out: Annotated[
        Path, typer.Option(help="Output parquet (token, proposal, 9 sub-metrics, epdms).")
    ],
    split: Annotated[str, typer.Option("--split", help="Cached split to score.")] = "navtrain",
    workspace: WorkspaceOption = Workspace.at().root,
    backend: Annotated[str | None, typer.Option(help="process, serial or ray.")] = None,
    workers: WorkersOption = None,
    address: RayAddressOption = None,
) -> None:
    """Score every vocabulary trajectory in every cached scene (distillation targets)."""
    ws = Workspace.at(workspace)
    config = load_stage_config(
        EvaluateConfig, "evaluate", {"backend": backend, "workers": workers, "ray_address": address}
    )
    rows = score_vocabulary(ws.metric_cache_dir(split), Path(anchors), Path(out), config)
    typer.echo(f"score-vocab {split}: {rows} rows -> {out}")
