"""Steps and their records: what makes one artifact, and whether it is current, stale or missing.

A step is one stage applied to one artifact (e.g. `train:tiny-s0`). Its identity is its
parameters plus the fingerprints of the artifacts it reads (its dependencies' outputs). After it
runs, the orchestrator writes a record beside the artifact (`<dir>/step.json` for a folder,
`<file>.step.json` for a file) holding exactly that, plus the artifact's own fingerprint. The
status of a step compares the record with today's parameters and inputs and names what changed.
"""

from __future__ import annotations

import importlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from flowdrive_pipeline import atomic
from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.manifest import MANIFEST_NAME, file_hash, read_manifest

State = Literal["current", "stale", "missing"]


@dataclass(frozen=True)
class Action:
    """A picklable call: `module:function(**kwargs)`, run in a worker process or a Ray task."""

    target: str  # "flowdrive_pipeline.fields.command:fields"
    kwargs: dict[str, Any] = field(default_factory=dict)

    def __call__(self) -> None:
        module, function = self.target.split(":")
        getattr(importlib.import_module(module), function)(**self.kwargs)


@dataclass(frozen=True)
class Step:
    """One artifact of an experiment and how it is made."""

    id: str  # "<stage>:<what>", unique in a plan, e.g. "fields:navtrain-s10-..."
    stage: str  # a stage of stages/*.toml
    output: Path  # the artifact folder or file
    params: dict[str, Any]  # everything that decides the artifact besides its inputs
    action: Action
    deps: tuple[str, ...] = ()  # ids of the steps whose outputs this one reads
    gpu: bool = False  # wants one accelerator when there is one
    # artifacts it reads that no step of the plan makes (a world synthesised and curated before
    # `flowdrive run`, as `make demo` does): a new world must make the step stale too
    sources: tuple[Path, ...] = ()


@dataclass(frozen=True)
class Status:
    state: State
    reasons: tuple[str, ...] = ()


def record_path(output: Path) -> Path:
    """Where a step's record lives: inside its folder, or beside its file."""
    if output.suffix:  # a file artifact (predictions/<split>.parquet, eval/<split>.parquet)
        return output.with_name(output.stem + ".step.json")
    return output / "step.json"


def artifact_fingerprint(output: Path) -> str | None:
    """The artifact's own identity: its manifest's fingerprint, or a hash of the file."""
    if not output.exists():
        return None
    if output.is_file():
        return file_hash(output)
    manifest = read_manifest(output) if (output / MANIFEST_NAME).exists() else None
    if manifest is None:
        return None  # a folder without a manifest is an unfinished artifact
    return manifest.fingerprint


def step_inputs(step: Step, steps: dict[str, Step]) -> dict[str, str | None]:
    """The fingerprints a step's identity includes: its dependencies' outputs and its sources."""
    inputs = {dep: artifact_fingerprint(steps[dep].output) for dep in step.deps}
    inputs.update({f"source:{path.name}": artifact_fingerprint(path) for path in step.sources})
    return inputs


def read_record(output: Path) -> dict[str, Any] | None:
    path = record_path(output)
    if not path.exists():
        return None
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise DataError(path, f"step record is not valid JSON ({exc.msg}); delete it") from exc


def write_record(step: Step, inputs: dict[str, str | None], wall_s: float) -> None:
    record = {
        "step": step.id,
        "stage": step.stage,
        "params": step.params,
        "inputs": inputs,
        "output": artifact_fingerprint(step.output),
        "wall_s": round(wall_s, 2),
    }
    atomic.write_json(record_path(step.output), json.loads(json.dumps(record, default=str)))


# Parameters the code gained after step records were written, each with the value that does
# what the code did before it: a record without the parameter is not stale while the plan
# holds that value (matched on the end of the parameter's path, e.g. a train step's
# "experiment.model.loss.driven"), so a new switch at its default retrains nothing.
NEUTRAL_NEW_PARAMETERS: dict[str, Any] = {"model.loss.driven": 0.0, "model.loss.smooth": 0.0}


# Action arguments that say where and how fast, not what: never make a step stale. A config
# file's location is not what either: the train step records the experiment it resolves to (its
# `experiment` parameter), so a moved clone or another worktree finds its runs current. Nor are
# synth's preview figures, nor the predictions file a sensor ablation's evaluation reads: it is
# its predict step's output, an input of the step already (absolute, it would make every step
# of a moved or copied workspace stale). Ignored in older records too.
NOT_PARAMS = {"workspace", "workers", "config", "preview", "predictions"}


def _neutral_addition(name: str, recorded: dict[str, Any], new: Any) -> bool:
    """The parameter is absent from the record and holds the value of the code before it."""
    if name in recorded:
        return False
    return any((name == key or name.endswith("." + key)) and new == value
               for key, value in NEUTRAL_NEW_PARAMETERS.items())  # fmt: skip


def status_of(step: Step, inputs: dict[str, str | None], upstream: dict[str, Status]) -> Status:
    """Compare the step's record with its parameters and inputs of today."""
    if artifact_fingerprint(step.output) is None:
        return Status("missing", (f"{step.output} does not exist",))
    record = read_record(step.output)
    if record is None:
        return Status("stale", ("no step record: made outside `flowdrive run`",))
    reasons = [f"input {dep} is {upstream[dep].state}" for dep in step.deps
               if dep in upstream and upstream[dep].state != "current"]  # fmt: skip
    params = _flatten(json.loads(json.dumps(step.params, default=str)))
    recorded = _flatten({k: v for k, v in record.get("params", {}).items() if k not in NOT_PARAMS})
    for name in sorted(set(params) | set(recorded)):
        old, new = recorded.get(name), params.get(name)
        if old != new and not _neutral_addition(name, recorded, new):
            reasons.append(f"parameter {name}: {_short(old)} -> {_short(new)}")
    for name, fingerprint in inputs.items():
        if record.get("inputs", {}).get(name) != fingerprint:
            reasons.append(f"input {name} changed")
    if record.get("output") != artifact_fingerprint(step.output):
        reasons.append("artifact changed since it was recorded")
    return Status("stale", tuple(reasons)) if reasons else Status("current")


def _flatten(values: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """{"a": {"b": 1}} -> {"a.b": 1}, so a changed parameter is named by its full path."""
    flat: dict[str, Any] = {}
    for key, value in values.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(_flatten(value, name + "."))
        else:
            flat[name] = value
    return flat


def _short(value: Any) -> str:
    text = json.dumps(value, default=str)
    return text if len(text) <= 40 else text[:37] + "..."
