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

from flowdrive_pipeline.cli_common import WorkspaceOption, runner_options, stage_options
from flowdrive_pipeline.config import config_from_flags
from flowdrive_pipeline.errors import ConfigError, StageFailed
from flowdrive_pipeline.pdm.submetrics import METRICS
from flowdrive_pipeline.planners import RULE_BASED
from flowdrive_pipeline.workspace import Workspace

option = stage_options("evaluate")
Backend, Workers, RayAddress, MaxFailureRate = runner_options("evaluate")
HumanFilter = Annotated[bool | None, option("human_filter", "navsim's human false-positive filter.",
                                            "--human-filter/--no-human-filter")]


def resolve_predictions(
    ws: Workspace, split: str, predictions: Path | None, run: str | None, agent: str | None
) -> Path:
    """Exactly one of --predictions / --run / --agent; an agent's predictions are written first."""
    from flowdrive_pipeline.metric_cache.cache import MetricCacheStore
    from flowdrive_pipeline.metrics.agents import write_store_predictions

    given = [x for x in (predictions, run, agent) if x is not None]
    if len(given) != 1:
        raise ConfigError("evaluate: give exactly one of --predictions, --run, --agent")
    if predictions is not None:
        return Path(predictions)
    if run is not None:
        return ws.run(run).predictions(split)
    path = ws.run(agent).predictions(split)
    write_store_predictions(agent, MetricCacheStore(ws.metric_cache_dir(split)).iter_shards(),
                            path)
    return path


def evaluate(
    split: Annotated[str, typer.Option("--split", help="Cached split to score.")] = "navtest",
    workspace: WorkspaceOption = Workspace.at().root,
    predictions: Annotated[Path | None, typer.Option(help="A predictions parquet.")] = None,
    run: Annotated[
        str | None, typer.Option(help="Score data/runs/<run>/predictions/<split>.parquet.")
    ] = None,
    agent: Annotated[
        str | None, typer.Option(help=f"Baseline agent: {' | '.join(RULE_BASED)}.")
    ] = None,
    backend: Backend = None,
    workers: Workers = None,
    ray_address: RayAddress = None,
    max_failure_rate: MaxFailureRate = None,
    build_metric_cache: Annotated[
        bool,
        typer.Option(
            "--build-metric-cache",
            help="If the split has no metric cache yet (or a stale metric-only one), build it "
            "from raw/ first (no features).",
        ),
    ] = False,
    reference: Annotated[
        str | None,
        typer.Option(help="With --build-metric-cache: the PDM-Closed reference, navsim (its "
                          "own, default) or ours (a deviation)."),
    ] = None,
    human_filter: HumanFilter = None,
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
    from flowdrive_pipeline.metric_cache.pdm_closed import REFERENCES
    from flowdrive_pipeline.metric_cache.split import build_split_metric_cache, needs_building
    from flowdrive_pipeline.metrics.stage import EvaluateConfig, results_location, run_evaluate
    from flowdrive_pipeline.metrics.two_stage_evaluate import (
        describe,
        evaluate_two_stage,
        two_stage_split,
    )

    ws = Workspace.at(workspace)
    config = config_from_flags(EvaluateConfig, "evaluate", locals())
    if reference is not None and reference not in REFERENCES:
        raise ConfigError(f"--reference {reference!r}: choose one of {', '.join(REFERENCES)}")
    if build_metric_cache and needs_building(ws, split, reference or "navsim",
                                             config.run_kwargs(f"reading {split}")):
        count = build_split_metric_cache(ws, split, config.backend, config.workers or None,
                                         reference=reference or "navsim")  # fmt: skip
        typer.echo(f"metric cache {split}: {count} scenes -> {ws.metric_cache_dir(split)}")
    path = resolve_predictions(ws, split, predictions, run, agent)
    eval_dir, base = results_location(ws.root, split, path, out)
    two_stage = two_stage_split(ws, split)
    if two_stage is not None:  # navhard-like: stage 1 x weighted stage 2, reactive traffic
        summary = evaluate_two_stage(ws, two_stage, path, eval_dir, config)
        typer.echo(describe(summary, split, eval_dir))
        return
    summary = run_evaluate(ws.metric_cache_dir(split), path, eval_dir, split, config, base)
    state = "up to date" if summary.get("skipped") else "scored"
    typer.echo(f"evaluate {split}: {headline(summary)} ({state}) -> {eval_dir}")
    if not summary.get("skipped"):
        means = summary["means"]
        typer.echo("  " + "  ".join(f"{k.upper()} {means[k]:.3f}" for k in METRICS))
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
    backend: Backend = None,
    workers: Workers = None,
    ray_address: RayAddress = None,
    max_failure_rate: MaxFailureRate = None,
    human_filter: HumanFilter = None,
) -> None:
    """Score every vocabulary trajectory in every cached scene (distillation targets)."""
    from flowdrive_pipeline.metrics.stage import EvaluateConfig
    from flowdrive_pipeline.metrics.vocab import score_vocabulary

    ws = Workspace.at(workspace)
    config = config_from_flags(EvaluateConfig, "evaluate", locals())
    rows = score_vocabulary(ws.metric_cache_dir(split), Path(anchors), Path(out), config)
    typer.echo(f"score-vocab {split}: {rows} rows -> {out}")
