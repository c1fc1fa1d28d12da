"""`flowdrive run`, `flowdrive status`, `flowdrive sweep`: whole experiments, resumable.

flowdrive run manifests/experiments/paper-cpu.toml [--workers 2]
flowdrive status manifests/experiments/paper-cpu.toml
flowdrive sweep --sigma 10 20 40 --seeds 0 1 [--config manifests/experiments/tiny.toml]
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from flowdrive_pipeline.cli_common import WorkspaceOption
from flowdrive_pipeline.errors import StageFailed
from flowdrive_pipeline.workspace import Workspace

if TYPE_CHECKING:  # experiments.plan imports numpy and shapely (via fields): not for `--help`
    from flowdrive_pipeline.experiments.plan import Plan

# `\[` keeps rich's markup (typer renders help through it) from taking `[plan]` for a style tag.
PlanArgument = Annotated[Path, typer.Argument(help="An experiment plan with a \\[plan] table.")]
ParallelOption = Annotated[
    int, typer.Option("--workers", help="Steps run side by side (one GPU each where present).")
]
BackendOption = Annotated[str, typer.Option("--backend", help="process (local) or ray.")]
WorldOption = Annotated[
    list[str] | None,
    typer.Option("--world", help="Replace a \\[world] synth flag: --world logs=8 (repeatable)."),
]
RayAddressOption = Annotated[
    str | None, typer.Option("--address", help="Ray cluster address for --backend ray.")
]


def execute_plan(
    plan: Plan, ws: Workspace, state_path: Path, workers: int, backend: str, address: str | None
) -> dict:
    """Run the plan's steps (skipping current ones), keeping the state manifest up to date."""
    from flowdrive_pipeline.experiments.expand import expand
    from flowdrive_pipeline.experiments.runner import execute
    from flowdrive_pipeline.experiments.state import StateManifest

    start = time.perf_counter()
    steps = expand(plan, ws)
    paths = [state_path]
    if plan.sweep is not None:  # the sweep manifest Table 3 is read from
        sweep_path = ws.root / "sweeps" / plan.sweep.prefix / "sweep.json"
        paths += [sweep_path] if sweep_path != state_path else []
    state = StateManifest(paths, plan, steps)
    outcomes = execute(steps, workers=workers, backend=backend, address=address,
                       on_update=state.update)  # fmt: skip
    wall = time.perf_counter() - start
    in_stages = sum(o.wall_s for o in outcomes.values())
    counts = {k: sum(o.state == k for o in outcomes.values())
              for k in ("done", "skipped", "failed", "blocked")}  # fmt: skip
    typer.echo(f"{plan.name}: {counts} in {wall:.0f} s ({in_stages:.0f} s inside stages) "
               f"-> {state_path}")  # fmt: skip
    failed = {sid: o.reason for sid, o in outcomes.items() if o.state in ("failed", "blocked")}
    if failed:
        raise StageFailed(f"{len(failed)} steps did not finish: {failed}")
    return outcomes


def run(
    plan_path: PlanArgument,
    workspace: WorkspaceOption = Workspace.at().root,
    workers: ParallelOption = 1,
    backend: BackendOption = "process",
    address: RayAddressOption = None,
    epochs: Annotated[int | None, typer.Option(help="Override the plan's epochs.")] = None,
    world: WorldOption = None,
) -> None:
    """Make every artifact of an experiment plan (stage DAG of stages/*.toml), then its report."""
    from dataclasses import replace

    from flowdrive_pipeline.experiments.plan import plan_from_toml, with_world_overrides

    plan = with_world_overrides(plan_from_toml(plan_path), world or [])
    plan = replace(plan, epochs=epochs) if epochs is not None else plan
    ws = Workspace.at(workspace)
    execute_plan(plan, ws, ws.root / "experiments" / plan.name / "state.json", workers,
                 backend, address)  # fmt: skip
    if plan.report and (plan.tables or plan.learning_curve is None):  # no tables: all of them
        from flowdrive_pipeline.report.stage import run_report

        run_report(ws, plan.report, list(plan.tables) or None, None, list(plan.seeds),
                    sweep=plan.sweep.prefix if plan.sweep else None)  # fmt: skip
    if plan.learning_curve is not None:
        from flowdrive_pipeline.report.learning_curve import write_learning_curve

        out_dir = ws.report_dir(plan.report or plan.name)
        typer.echo(write_learning_curve(ws, out_dir, plan.learning_curve, list(plan.seeds),
                                        plan.test_split))  # fmt: skip
        typer.echo(f"learning curve written to {out_dir}")


def status(
    plan_path: PlanArgument,
    workspace: WorkspaceOption = Workspace.at().root,
    world: WorldOption = None,
) -> None:
    """List every artifact of a plan as current, stale (and why) or missing."""
    from flowdrive_pipeline.experiments.expand import expand
    from flowdrive_pipeline.experiments.plan import plan_from_toml, with_world_overrides
    from flowdrive_pipeline.experiments.state import format_status, statuses

    plan = with_world_overrides(plan_from_toml(plan_path), world or [])
    steps = expand(plan, Workspace.at(workspace))
    typer.echo(format_status(steps, statuses(steps)))


def sweep(
    ctx: typer.Context,
    config: Annotated[
        Path, typer.Option("--config", help="Experiment trained at every grid point.")
    ] = Path("manifests/experiments/tiny.toml"),
    train_split: Annotated[str, typer.Option(help="Split to train on.")] = "navtrain",
    test_split: Annotated[str, typer.Option(help="Split to predict and score.")] = "navtest",
    epochs: Annotated[int | None, typer.Option(help="Override the experiment's epochs.")] = None,
    prefix: Annotated[str, typer.Option(help="Runs are <prefix>-<point>-s<seed>.")] = "sweep",
    show_status: Annotated[
        bool, typer.Option("--status", help="Only list the sweep's artifacts and their state.")
    ] = False,
    workspace: WorkspaceOption = Workspace.at().root,
    workers: ParallelOption = 1,
    backend: BackendOption = "process",
    address: RayAddressOption = None,
) -> None:
    """The flow-field parameter sweep (FlowDrive Table 3), resumable.

    Grid flags take one or more values: --sigma 10 20 40 --eta 1 0.5 --k-lat 1 --k-lon 10
    --seeds 0 1 2; parameters not given keep the paper's best setting. Every point x seed runs
    fields (train and test split) -> train -> predict -> evaluate as run
    `<prefix>-<point>-s<seed>`, each step skipped when current. The sweep manifest is
    data/sweeps/<prefix>/sweep.json; the table goes to data/reports/<prefix>/.
    """
    from flowdrive_pipeline.experiments.grid import parse_grid, parse_seeds
    from flowdrive_pipeline.experiments.plan import Plan, SweepSpec

    seeds, rest = parse_seeds(list(ctx.args))
    grid = parse_grid(rest)
    plan = Plan(name=prefix, seeds=tuple(seeds), train_split=train_split, test_split=test_split,
                epochs=epochs, sweep=SweepSpec(config, grid, prefix))  # fmt: skip
    ws = Workspace.at(workspace)
    if show_status:
        from flowdrive_pipeline.experiments.expand import expand
        from flowdrive_pipeline.experiments.state import format_status, statuses

        steps = expand(plan, ws)
        typer.echo(format_status(steps, statuses(steps)))
        return
    execute_plan(plan, ws, ws.root / "sweeps" / prefix / "sweep.json", workers, backend, address)
    from flowdrive_pipeline.report.stage import run_report

    run_report(ws, prefix, ["sweep"], test_split, seeds, sweep=prefix)
