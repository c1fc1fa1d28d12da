"""An experiment plan (manifests/experiments/<plan>.toml, table `[plan]`) and its steps.

    [plan]
    name = "paper-cpu"
    seeds = [0, 1]                 # every learned run is trained once per seed: <run>-s<seed>
    epochs = 6                     # optional: overrides every learned run's [train] epochs
    run_epochs = { ego-mlp = 30 }  # optional: per base run, over `epochs` (a cheap baseline
                                   # trained to convergence while the big models keep a budget)
    tables = ["main", "ablation"]  # rows of manifests/experiments/tables.toml: the runs to make
    report = "paper-cpu"           # optional: `flowdrive report` at the end, to reports/<name>/
    [world]                        # optional: `flowdrive synth` flags (else the world must exist)
    logs = 12
    [sweep]                        # optional: FlowDrive Table 3
    config = "manifests/experiments/tiny.toml"
    sigma = [10, 20, 40]
    [followups]                    # optional: `flowdrive synth-followups` flags for the
    groups_per_log = 1             # two-stage split of a table with `two_stage_split`
    [learning_curve]               # optional: EPDMS against the number of training scenes
    train_scenes = [250, 500, 0]   # max_train_samples of each point (0 = all of train_split)
    epochs = [16, 8, 4]            # optional, one per point (default: the plan's epochs)
    rows = [{ run = "tiny", label = "FlowDrive (tiny)" }]   # runs lc-tiny-n250-s<seed>, ...

A table row `{ run = "tiny" }` is trained from manifests/experiments/tiny.toml (or its `config`);
a row `{ run = "human", agent = "human" }` is a baseline agent, evaluated only. A table with
`two_stage_split = "navhard"` also has its rows scored two-stage: the plan renders the follow-up
scenes (`synth-followups`), caches that split and predicts / evaluates every row's runs on it.
A table with `sensor_ablation = ["zeroed", "shuffled"]` has its learned rows that read sensors
also predicted with those `--sensors` and evaluated (report/sensor_ablation.py).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from flowdrive_pipeline.config import stage_defaults
from flowdrive_pipeline.errors import ConfigError
from flowdrive_pipeline.experiments.dag import ancestors, load_stages
from flowdrive_pipeline.experiments.grid import grid_points, point_label
from flowdrive_pipeline.fields.scene_fields import PAPER_DEFAULTS
from flowdrive_pipeline.predict.variants import check_mode
from flowdrive_pipeline.workspace import EXPERIMENTS_DIR, REPO_ROOT


@dataclass(frozen=True)
class LearnedRun:
    run: str  # base name; seeds add -s<seed>
    config: Path
    point: dict[str, float] = field(default_factory=dict)  # fields parameters ({} = defaults)
    train: dict[str, Any] = field(default_factory=dict)  # [train] overrides (learning curve)


@dataclass(frozen=True)
class SweepSpec:
    config: Path
    grid: dict[str, list[float]]
    prefix: str = "sweep"

    def runs(self) -> list[LearnedRun]:
        return [LearnedRun(f"{self.prefix}-{point_label(p)}", self.config, p)
                for p in grid_points(self.grid)]  # fmt: skip


@dataclass(frozen=True)
class CurveModel:
    run: str  # base run of its config, e.g. "tiny"
    label: str
    config: Path


@dataclass(frozen=True)
class LearningCurve:
    """Every model trained on `train_scenes[i]` scenes (`max_train_samples`, 0 = all) for
    `epochs[i]` epochs (None: the plan's) as run `<prefix>-<model>-n<scenes|all>`."""

    models: tuple[CurveModel, ...]
    train_scenes: tuple[int, ...]
    epochs: tuple[int, ...] | None = None
    prefix: str = "lc"

    def run_name(self, model: CurveModel, scenes: int) -> str:
        return f"{self.prefix}-{model.run}-n{scenes or 'all'}"

    def points(self) -> list[tuple[CurveModel, int, LearnedRun]]:
        """(model, training scenes asked for, its learned run) per model and point."""
        out = []
        for model in self.models:
            for i, scenes in enumerate(self.train_scenes):
                train: dict[str, Any] = {"max_train_samples": scenes}
                if self.epochs is not None:
                    train["epochs"] = self.epochs[i]
                run = LearnedRun(self.run_name(model, scenes), model.config, train=train)
                out.append((model, scenes, run))
        return out


@dataclass(frozen=True)
class Plan:
    name: str
    seeds: tuple[int, ...] = (0,)
    train_split: str = "navtrain"
    test_split: str = "navtest"
    epochs: int | None = None
    world: dict[str, Any] | None = None
    anchors_k: int = 20
    runs: tuple[LearnedRun, ...] = ()
    agents: tuple[str, ...] = ()
    sweep: SweepSpec | None = None
    tables: tuple[str, ...] = ()
    report: str | None = None
    stage_workers: int = 1  # worker processes inside one stage (cache, fields, evaluate)
    two_stage_split: str | None = None  # navhard-like split the two-stage rows are scored on
    two_stage_runs: frozenset[str] = frozenset()  # base runs / agents of those rows
    followups: dict[str, Any] = field(default_factory=dict)  # synth-followups flags
    # base run -> the `predict --sensors` variants its tables ask for (sensor_ablation)
    sensor_ablation: dict[str, tuple[str, ...]] = field(default_factory=dict)
    learning_curve: LearningCurve | None = None

    def sweep_runs(self) -> list[tuple[dict[str, float], str]]:
        """(point, base run) per sweep point; a point identical to a table row (same config,
        default fields) reuses that row's runs instead of training them twice."""
        if self.sweep is None:
            return []
        defaults = {k: float(stage_defaults("fields")[k]) for k in PAPER_DEFAULTS}
        same = {r.config.resolve(): r.run for r in self.runs if not r.point}
        out = []
        for run in self.sweep.runs():
            reuse = same.get(run.config.resolve()) if run.point == defaults else None
            out.append((run.point, reuse or run.run))
        return out

    def learned_runs(self) -> list[LearnedRun]:
        rows = {r.run for r in self.runs}
        sweep = [LearnedRun(run, self.sweep.config, point) for point, run in self.sweep_runs()
                 if run not in rows] if self.sweep else []  # fmt: skip
        curve = [run for _, _, run in self.learning_curve.points()] if self.learning_curve \
            else []
        return [*self.runs, *sweep, *curve]


def _resolve(path: str | Path) -> Path:
    path = Path(path)
    if path.exists() or path.is_absolute():
        return path
    for base in (REPO_ROOT, EXPERIMENTS_DIR):
        if (base / path).exists():
            return base / path
    raise ConfigError(f"experiment config {path} not found (relative to . or {EXPERIMENTS_DIR})")


def rows_to_runs(tables: dict[str, Any], names: list[str]) -> tuple[list[LearnedRun], list[str]]:
    """The learned runs and agents the chosen tables' rows name (each once)."""
    runs: dict[str, LearnedRun] = {}
    agents: dict[str, None] = {}
    for name in names:
        if name not in tables:
            raise ConfigError(f"tables.toml has no table {name!r}; defined: {sorted(tables)}")
        for row in tables[name].get("rows", []):
            if "agent" in row:
                agents[row["agent"]] = None
            else:
                runs.setdefault(row["run"], LearnedRun(
                    row["run"], _resolve(row.get("config", f"{row['run']}.toml"))))  # fmt: skip
    return list(runs.values()), list(agents)


def with_run_epochs(path: Path, runs: list[LearnedRun], run_epochs: dict[str, Any]
                    ) -> list[LearnedRun]:  # fmt: skip
    """The runs with `[plan] run_epochs` set as their [train] epochs; a name that is no row's
    run, or a count below 1, is a ConfigError naming the plan."""
    unknown = set(run_epochs) - {r.run for r in runs}
    if unknown:
        raise ConfigError(f"{path}: [plan] run_epochs names runs no table row has: "
                          f"{sorted(unknown)}")  # fmt: skip
    if any(not isinstance(n, int) or n < 1 for n in run_epochs.values()):
        raise ConfigError(f"{path}: [plan] run_epochs values must be integers >= 1")
    return [replace(r, train={**r.train, "epochs": run_epochs[r.run]}) if r.run in run_epochs
            else r for r in runs]  # fmt: skip


def two_stage_of_tables(
    tables: dict[str, Any], names: list[str]
) -> tuple[str | None, frozenset[str]]:
    """The two-stage split of the chosen tables (one at most) and the runs of their rows."""
    splits = {tables[n]["two_stage_split"] for n in names if "two_stage_split" in tables[n]}
    if len(splits) > 1:
        raise ConfigError(f"tables {names} name different two-stage splits {sorted(splits)}")
    runs = frozenset(row["run"] for n in names if "two_stage_split" in tables[n]
                     for row in tables[n].get("rows", []))  # fmt: skip
    return (splits.pop() if splits else None), runs


def sensor_ablation_of_tables(
    tables: dict[str, Any], names: list[str]
) -> dict[str, tuple[str, ...]]:
    """Learned run -> the sensor variants of the chosen tables that list it (in table order)."""
    out: dict[str, dict[str, None]] = {}
    for name in names:
        modes = tuple(tables[name].get("sensor_ablation", ()))
        for mode in modes:
            check_mode(mode)
        for row in tables[name].get("rows", []) if modes else []:
            if "agent" not in row:
                out.setdefault(row["run"], {}).update(dict.fromkeys(modes))
    return {run: tuple(modes) for run, modes in out.items()}


def learning_curve_from(path: Path, raw: dict[str, Any]) -> LearningCurve:
    """The plan's `[learning_curve]` table, checked."""
    spec = dict(raw)
    unknown = set(spec) - {"train_scenes", "epochs", "rows", "prefix"}
    if unknown:
        raise ConfigError(f"{path}: unknown [learning_curve] keys {sorted(unknown)}")
    scenes = tuple(int(n) for n in spec.get("train_scenes", ()))
    if not scenes or any(n < 0 for n in scenes) or len(set(scenes)) < len(scenes):
        raise ConfigError(f"{path}: [learning_curve] train_scenes must be distinct counts >= 0 "
                          "(0 = the whole training split)")  # fmt: skip
    epochs = tuple(int(e) for e in spec["epochs"]) if "epochs" in spec else None
    if epochs is not None and (len(epochs) != len(scenes) or min(epochs) < 1):
        raise ConfigError(f"{path}: [learning_curve] epochs needs one count >= 1 per point")
    rows = spec.get("rows", [])
    if not rows:
        raise ConfigError(f"{path}: [learning_curve] names no rows (models)")
    models = tuple(CurveModel(r["run"], r.get("label", r["run"]),
                              _resolve(r.get("config", f"{r['run']}.toml"))) for r in rows)
    return LearningCurve(models, scenes, epochs, str(spec.get("prefix", "lc")))


def _command_table(path: Path, raw: dict[str, Any], table: str, command: str,
                   allowed: set[str]) -> dict[str, Any]:
    """A plan table of `flowdrive <command>` flags (the plan calls the command with its keys), so
    a misspelt key fails here, in one line, rather than when its step runs."""
    values = dict(raw.get(table, {}))
    if set(values) - allowed:
        raise ConfigError(f"{path}: [{table}] keys {sorted(set(values) - allowed)} are not "
                          f"{command} flags a plan may set ({sorted(allowed)})")
    return values


def world_keys() -> set[str]:
    """The `flowdrive synth` flags a plan's [world] may set."""
    return {*stage_defaults("synth"), "no_cameras"}


def with_world_overrides(plan: Plan, assignments: list[str]) -> Plan:
    """The plan with `flowdrive run --world KEY=VALUE` replacing [world] keys (a value is read
    as TOML: 8, 0.25, true, "CAM_F0"; a bare word is a string), e.g. a smaller demo world."""
    if not assignments:
        return plan
    if plan.world is None:
        raise ConfigError(f"plan {plan.name}: --world given, but the plan makes no world "
                          "(it has no [world] table)")  # fmt: skip
    world, allowed = dict(plan.world), world_keys()
    for item in assignments:
        key, sep, text = item.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or key not in allowed:
            raise ConfigError(f"--world {item!r}: expected KEY=VALUE, KEY one of "
                              f"{sorted(allowed)}")  # fmt: skip
        try:
            world[key] = tomllib.loads(f"v = {text.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            world[key] = text.strip()
    return replace(plan, world=world)


def plan_from_toml(path: Path, tables_path: Path = EXPERIMENTS_DIR / "tables.toml") -> Plan:
    try:
        raw = tomllib.loads(path.read_text())
        tables = tomllib.loads(tables_path.read_text()).get("tables", {})
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read the experiment plan ({exc})") from exc
    if "plan" not in raw:
        raise ConfigError(f"{path}: not an experiment plan (no [plan] table)")
    spec = dict(raw["plan"])
    unknown = set(spec) - {"name", "seeds", "train_split", "test_split", "epochs", "tables",
                           "report", "stage_workers", "anchors_k", "run_epochs"}  # fmt: skip
    if unknown:
        raise ConfigError(f"{path}: unknown [plan] keys {sorted(unknown)}")
    runs, agents = rows_to_runs(tables, list(spec.get("tables", [])))
    runs = with_run_epochs(path, runs, spec.get("run_epochs", {}))
    two_stage_split, two_stage_runs = two_stage_of_tables(tables, list(spec.get("tables", [])))
    # the split names come from the tables (two_stage_split) and the plan (test_split)
    followups = _command_table(path, raw, "followups", "synth-followups",
                               set(stage_defaults("synth-followups")) - {"split", "source_split"})
    world = _command_table(path, raw, "world", "synth", world_keys())
    sweep = None
    if "sweep" in raw:
        sw = dict(raw["sweep"])
        grid = {k: [float(v) for v in sw.pop(k, [d])] for k, d in PAPER_DEFAULTS.items()}
        sweep = SweepSpec(_resolve(sw.pop("config")), grid, sw.pop("prefix", "sweep"))
        if sw:
            raise ConfigError(f"{path}: unknown [sweep] keys {sorted(sw)}")
    return Plan(
        name=spec.get("name", path.stem), seeds=tuple(spec.get("seeds", [0])),
        train_split=spec.get("train_split", "navtrain"),
        test_split=spec.get("test_split", "navtest"), epochs=spec.get("epochs"),
        world=world if "world" in raw else None, anchors_k=int(spec.get("anchors_k", 20)),
        runs=tuple(runs),
        agents=tuple(agents), sweep=sweep, tables=tuple(spec.get("tables", [])),
        report=spec.get("report"), stage_workers=int(spec.get("stage_workers", 1)),
        two_stage_split=two_stage_split, two_stage_runs=two_stage_runs,
        followups=followups,
        sensor_ablation=sensor_ablation_of_tables(tables, list(spec.get("tables", []))),
        learning_curve=learning_curve_from(path, raw["learning_curve"])
        if "learning_curve" in raw else None,
    )  # fmt: skip


def check_against_dag(steps: list[Any]) -> None:
    """Every dependency of a step must come from a stage upstream of it in stages/*.toml."""
    stages = load_stages()
    by_id = {s.id: s for s in steps}
    for step in steps:
        if step.stage not in stages:
            raise ConfigError(f"step {step.id}: stage {step.stage!r} is not in stages/*.toml")
        for dep in step.deps:
            if by_id[dep].stage not in ancestors(step.stage, stages):
                raise ConfigError(f"step {step.id} reads {dep}, which stages/*.toml does not "
                                  f"declare upstream of {step.stage}")  # fmt: skip
