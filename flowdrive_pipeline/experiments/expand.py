"""A plan -> its steps: world, caches, anchors, fields per parameter set, runs x seeds, scores.

Steps are listed in dependency order; artifacts shared by several runs (a split's cache, the
default fields) appear once.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from flowdrive_pipeline.config import stage_defaults
from flowdrive_pipeline.experiments.actions import (
    FIELD_KEYS,
    fields_id,
    resolved_experiment,
)
from flowdrive_pipeline.experiments.plan import LearnedRun, Plan, check_against_dag
from flowdrive_pipeline.experiments.steps import NOT_PARAMS, Action, Step
from flowdrive_pipeline.metrics.stage import results_location
from flowdrive_pipeline.predict.variants import predictions_name, reads_sensors
from flowdrive_pipeline.workspace import Workspace, seeded_run, two_stage_folder

COMMAND = "flowdrive_pipeline.{}.command:{}"


def _step(stage: str, what: str, output: Path, action: Action, deps: list[str],
          gpu: bool = False, sources: tuple[Path, ...] = ()) -> Step:  # fmt: skip
    params = {"stage_defaults": stage_defaults(stage),
              **{k: v for k, v in action.kwargs.items() if k not in NOT_PARAMS}}  # fmt: skip
    return Step(f"{stage}:{what}", stage, output, params, action, tuple(deps), gpu, sources)


class StepList:
    """Steps by id, in insertion (= dependency) order; adding an id twice keeps the first."""

    def __init__(self) -> None:
        self.steps: dict[str, Step] = {}

    def add(self, step: Step) -> str:
        self.steps.setdefault(step.id, step)
        return step.id


def world_steps(plan: Plan, ws: Workspace, out: StepList) -> dict[str, str]:
    """synth and curate (when the plan declares a world), the two-stage follow-ups (when a table
    asks for them) and the cache of every split the plan scores on: split -> cache step id."""
    root = str(ws.root)
    deps: list[str] = []
    # a world made before the run (`make demo`, real data): what reads it follows its manifests
    sources = (ws.raw, ws.raw / "curation") if plan.world is None else ()
    if plan.world is not None:  # a world made here is curated as NAVSIM curates its splits
        action = Action(COMMAND.format("synth", "synth"), {"workspace": root, **plan.world})
        synth = out.add(_step("synth", "world", ws.raw, action, []))
        action = Action(COMMAND.format("curation", "curate"),
                        {"workspace": root, "workers": plan.stage_workers})  # fmt: skip
        deps = [out.add(_step("curate", "world", ws.raw / "curation", action, [synth]))]
    splits = {split: deps for split in (plan.train_split, plan.test_split)}
    if plan.two_stage_split is not None:
        split = plan.two_stage_split
        kwargs = {"workspace": root, "split": split, "source_split": plan.test_split,
                  "workers": plan.stage_workers, **plan.followups}  # fmt: skip
        action = Action("flowdrive_pipeline.synth.followups_command:synth_followups", kwargs)
        followups = _step("synth-followups", split, ws.raw / two_stage_folder(split), action, deps,
                          sources=sources)  # fmt: skip
        splits[split] = [out.add(followups)]
    caches = {}
    for split, split_deps in splits.items():
        action = Action(COMMAND.format("cache", "cache"),
                        {"split": split, "workspace": root, "workers": plan.stage_workers})
        caches[split] = out.add(_step("cache", split, ws.cache_dir(split), action, split_deps,
                                      sources=sources))  # fmt: skip
    return caches


def fields_step(plan: Plan, ws: Workspace, out: StepList, split: str, point: dict[str, float],
                cache_step: str) -> str:  # fmt: skip
    param_id = fields_id(split, point)
    action = Action(COMMAND.format("fields", "fields"),
                    {"split": split, "workspace": str(ws.root), "workers": plan.stage_workers,
                     **point})  # fmt: skip
    return out.add(_step("fields", param_id, ws.fields_dir(param_id), action, [cache_step]))


def learned_steps(plan: Plan, ws: Workspace, out: StepList, learned: LearnedRun,
                  caches: dict[str, str], anchors: str) -> None:  # fmt: skip
    """train -> predict -> evaluate of one learned run, once per seed (and its sensor
    variants when a table asks for them and the model reads sensors)."""
    from flowdrive_pipeline.model import needs_fields

    epochs = learned.train.get("epochs", plan.epochs)
    extra = {k: v for k, v in learned.train.items() if k != "epochs"}  # max_train_samples
    if plan.train_split != stage_defaults("train")["train_split"]:  # train where the plan says
        extra["train_split"] = plan.train_split
    base = resolved_experiment(str(learned.config), None, epochs, None, extra)
    deps, fields = [caches[plan.train_split], anchors], None
    # spelled out, so a table row (default fields) and a sweep point on the same parameters
    # are one step with one record
    defaults = stage_defaults("fields")
    point = {k: float(learned.point.get(k, defaults[k])) for k in FIELD_KEYS}
    if needs_fields(base.model):
        fields = fields_id(plan.train_split, point)
        for split in dict.fromkeys((plan.train_split, plan.test_split)):  # val sees the same
            deps.append(fields_step(plan, ws, out, split, point, caches[split]))
    for seed in plan.seeds:
        run = seeded_run(learned.run, seed)
        kwargs = {"workspace": str(ws.root), "config": str(learned.config), "run": run,
                  "seed": seed, "epochs": epochs, "fields": fields,
                  **({"train_overrides": extra} if extra else {})}  # fmt: skip
        train = _step("train", run, ws.run_dir(run),
                      Action("flowdrive_pipeline.experiments.actions:train_run", kwargs),
                      deps, gpu=True)  # fmt: skip
        resolved = resolved_experiment(str(learned.config), seed, epochs, fields, extra).to_dict()
        train = Step(train.id, train.stage, train.output,
                     {**train.params, "experiment": resolved}, train.action, train.deps, True)
        out.add(train)
        for split in scored_splits(plan, learned.run):
            score_steps(plan, ws, out, run, train.id, caches[split], split)
        if reads_sensors(base.model):  # not the ego MLP, not GT perception: nothing to take
            for mode in plan.sensor_ablation.get(learned.run, ()):
                sensor_steps(plan, ws, out, run, train.id, caches[plan.test_split], mode)


def sensor_steps(plan: Plan, ws: Workspace, out: StepList, run: str, train: str, cache: str,
                 mode: str) -> None:  # fmt: skip
    """predict --sensors <mode> and evaluate those predictions on the test split."""
    root, split = str(ws.root), plan.test_split
    name = predictions_name(split, mode)
    predictions = ws.run(run).predictions(name)
    action = Action(COMMAND.format("predict", "predict"),
                    {"run": run, "split": split, "workspace": root, "sensors": mode})
    predict = out.add(_step("predict", f"{run}/{name}", predictions, action, [train, cache],
                            gpu=True))  # fmt: skip
    folder, base = results_location(ws.root, split, predictions)
    action = Action(COMMAND.format("metrics", "evaluate"),
                    {"split": split, "workspace": root, "workers": plan.stage_workers,
                     "predictions": str(predictions)})  # fmt: skip
    out.add(_step("evaluate", f"{run}/{name}", folder / f"{base}.parquet", action, [predict]))


def scored_splits(plan: Plan, run: str) -> list[str]:
    """The test split, and the two-stage split when a two-stage table has the run as a row."""
    two_stage = plan.two_stage_split is not None and run in plan.two_stage_runs
    return [plan.test_split, plan.two_stage_split] if two_stage else [plan.test_split]


def score_steps(plan: Plan, ws: Workspace, out: StepList, run: str, train: str | None,
                cache: str, split: str) -> None:  # fmt: skip
    """predict (learned runs) and evaluate on `split` (two-stage when it has a mapping)."""
    root = str(ws.root)
    evaluate_kwargs: dict[str, Any] = {"split": split, "workspace": root,
                                       "workers": plan.stage_workers}  # fmt: skip
    deps = [cache]
    if train is None:  # a baseline agent: evaluate writes its predictions itself
        evaluate_kwargs["agent"] = run
    else:
        predictions = ws.run(run).predictions(split)
        action = Action(COMMAND.format("predict", "predict"),
                        {"run": run, "split": split, "workspace": root})
        deps = [out.add(_step("predict", f"{run}/{split}", predictions, action,
                              [train, cache], gpu=True))]  # fmt: skip
        evaluate_kwargs["run"] = run
    evaluation = ws.run(run).eval_table(split)
    action = Action(COMMAND.format("metrics", "evaluate"), evaluate_kwargs)
    out.add(_step("evaluate", f"{run}/{split}", evaluation, action, deps))


def expand(plan: Plan, ws: Workspace) -> list[Step]:
    """Every step of the plan, dependencies first, checked against the stage DAG."""
    out = StepList()
    caches = world_steps(plan, ws, out)
    action = Action(COMMAND.format("anchors", "anchors"),
                    {"k": plan.anchors_k, "split": plan.train_split, "workspace": str(ws.root)})
    anchors = out.add(_step("anchors", f"k{plan.anchors_k}", ws.anchors_dir(plan.anchors_k),
                            action, [caches[plan.train_split]]))  # fmt: skip
    for agent in plan.agents:
        for split in scored_splits(plan, agent):
            score_steps(plan, ws, out, agent, None, caches[split], split)
    for learned in plan.learned_runs():
        learned_steps(plan, ws, out, learned, caches, anchors)
    steps = list(out.steps.values())
    check_against_dag(steps)
    return steps
