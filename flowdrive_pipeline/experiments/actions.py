"""What a step runs, for the steps that are more than one stage command with flags.

Everything here is importable by name so a step's `Action` pickles to a worker process or a Ray
task. Stage commands are called as the CLI would call them (their flags are the contract).
"""

from __future__ import annotations

from pathlib import Path

from flowdrive_pipeline.config import load_stage_config
from flowdrive_pipeline.fields.stage import FieldsConfig, fields_param_id
from flowdrive_pipeline.workspace import Workspace

FIELD_KEYS: tuple[str, ...] = ("sigma", "eta", "k_lat", "k_lon")


def fields_id(split: str, point: dict[str, float]) -> str:
    """The folder name `flowdrive fields --split S --sigma ...` writes (fields/<param-id>/)."""
    floats = {k: float(v) for k, v in point.items()}  # 10 and 10.0 name the same folder
    return fields_param_id(load_stage_config(FieldsConfig, "fields", {"split": split, **floats}))


def train_run(
    workspace: str, config: str, run: str, seed: int | None, epochs: int | None,
    fields: str | None, train_overrides: dict | None = None,
) -> None:  # fmt: skip
    """`flowdrive train` with a seed (the experiment's [train] seed overridden) and, for a
    learning-curve point, other [train] values (`max_train_samples`); an interrupted training
    of the same request resumes."""
    from flowdrive_pipeline.train.config import load_experiment
    from flowdrive_pipeline.train.stage import run_train

    overrides = {"seed": seed, "epochs": epochs, "fields": fields, **(train_overrides or {})}
    experiment = load_experiment(Path(config), overrides)
    # a training the run was killed in continues from its last checkpoint
    result = run_train(experiment, Workspace.at(workspace), run, False, continue_interrupted=True)
    state = "up to date" if result.skipped else "trained"
    print(f"train {run}: {state} ({result.summary.get('step', 0)} steps)")


def resolved_experiment(config: str, seed: int | None, epochs: int | None, fields: str | None,
                        train_overrides: dict | None = None):  # fmt: skip
    """The experiment as training will see it (for the step's parameters)."""
    from flowdrive_pipeline.train.config import load_experiment

    overrides = {"seed": seed, "epochs": epochs, "fields": fields, **(train_overrides or {})}
    return load_experiment(Path(config), overrides)
