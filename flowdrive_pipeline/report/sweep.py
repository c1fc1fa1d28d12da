"""`flowdrive sweep`: the paper's flow-field parameter study (FlowDrive Table 3).

For every grid point: fields (train and test split) -> train -> predict -> evaluate, then one
table row per point. Each step is its own stage with its own manifest, so a rerun skips what is
already done and an interrupted sweep resumes at the first missing step.

    flowdrive sweep --sigma 10 20 40 --eta 1 0.5 --config manifests/experiments/tiny.toml
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from flowdrive_pipeline.config import load_stage_config
from flowdrive_pipeline.fields.command import fields as fields_stage
from flowdrive_pipeline.fields.stage import FieldsConfig, fields_param_id
from flowdrive_pipeline.metrics.command import evaluate as evaluate_stage
from flowdrive_pipeline.predict.command import predict as predict_stage
from flowdrive_pipeline.report.grid import grid_points, point_label
from flowdrive_pipeline.report.stage import write_table
from flowdrive_pipeline.report.tables import TableRow, TableSpec
from flowdrive_pipeline.train.command import train as train_stage
from flowdrive_pipeline.workspace import Workspace

COLUMNS: tuple[str, ...] = ("σ", "η", "k_lat", "k_lon")


@dataclass(frozen=True)
class SweepPlan:
    config: Path  # experiment TOML trained at every grid point
    train_split: str
    test_split: str
    epochs: int | None = None
    prefix: str = "sweep"  # runs are named <prefix>-<point label>


def fields_for(workspace: Workspace, split: str, point: dict[str, float]) -> str:
    """Build (or reuse) the fields of one grid point for one split; returns its param-id."""
    fields_stage(split=split, workspace=workspace.root, **point)
    overrides = {"split": split, **point}
    return fields_param_id(load_stage_config(FieldsConfig, "fields", overrides))


def run_point(workspace: Workspace, plan: SweepPlan, point: dict[str, float]) -> str:
    """fields -> train -> predict -> evaluate for one grid point; returns the run name."""
    run = f"{plan.prefix}-{point_label(point)}"
    train_fields = fields_for(workspace, plan.train_split, point)
    fields_for(workspace, plan.test_split, point)  # validation loss sees the same parameters
    train_stage(config=plan.config, run=run, epochs=plan.epochs, fields=train_fields,
                workspace=workspace.root)  # fmt: skip
    predict_stage(run=run, split=plan.test_split, workspace=workspace.root)
    evaluate_stage(split=plan.test_split, run=run, workspace=workspace.root)
    return run


def run_sweep(workspace: Workspace, plan: SweepPlan, grid: dict[str, list[float]]) -> str:
    """Run every grid point, then write the sweep table; returns its markdown."""
    rows = []
    for point in grid_points(grid):
        run = run_point(workspace, plan, point)
        values = dict(zip(COLUMNS, (f"{v:g}" for v in point.values()), strict=True))
        rows.append(TableRow(run=run, label=point_label(point), extra=values))
    spec = TableSpec(
        name="sweep",
        title="Flow-field parameters (FlowDrive Table 3)",
        split=plan.test_split,
        rows=tuple(rows),
        extra_columns=COLUMNS,
    )
    return write_table(spec, workspace, workspace.report_dir(plan.prefix))
