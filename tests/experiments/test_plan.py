from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

import pytest

from flowdrive_pipeline.errors import ConfigError
from flowdrive_pipeline.experiments.dag import load_stages, paths_overlap, stage_order
from flowdrive_pipeline.experiments.expand import expand
from flowdrive_pipeline.experiments.plan import (
    check_against_dag,
    plan_from_toml,
    with_world_overrides,
)
from flowdrive_pipeline.experiments.state import sweep_points
from flowdrive_pipeline.experiments.steps import Action, Step
from flowdrive_pipeline.workspace import EXPERIMENTS_DIR, Workspace


def test_the_stage_dag_follows_reads_and_writes_of_stages_toml() -> None:
    order = stage_order(load_stages())
    for before, after in [("synth", "cache"), ("cache", "fields"), ("fields", "train"),
                          ("anchors", "train"), ("train", "predict"), ("predict", "evaluate")]:
        assert order.index(before) < order.index(after)  # fmt: skip
    assert paths_overlap("data/runs/<run>/checkpoints/<checkpoint>", "data/runs/<run>/checkpoints/")
    assert paths_overlap("anchors/k<K>/anchors.npy", "anchors/k<K>/anchors.npy")
    assert not paths_overlap("runs/<run>/predictions/<split>.parquet", "runs/<run>/config.toml")


def test_a_dependency_the_stage_files_do_not_declare_is_refused() -> None:
    train = Step("train:x", "train", Path("runs/x"), {}, Action("m:f"))
    wrong = Step("anchors:k8", "anchors", Path("a"), {}, Action("m:f"), deps=("train:x",))
    with pytest.raises(ConfigError, match="does not declare upstream"):
        check_against_dag([train, wrong])


def test_paper_plan_expands_tables_rows_seeds_and_sweep(tmp_path: Path) -> None:
    plan = plan_from_toml(EXPERIMENTS_DIR / "paper-cpu.toml")
    assert plan.seeds == (0, 1) and "human" in plan.agents
    steps = expand(plan, Workspace.at(tmp_path))
    ids = [s.id for s in steps]
    assert len(ids) == len(set(ids)) and ids[:2] == ["synth:world", "curate:world"]
    trains = [i for i in ids if i.startswith("train:")]
    # 8 learned table rows + sweep points σ 20, 40 (σ 10 is the `tiny` row itself), x 2 seeds
    assert len(trains) == (8 + 2) * 2
    assert "train:tiny-s1" in trains and "train:sweep-s10-e1-klat1-klon10-s0" not in trains
    points = sweep_points(plan)
    assert [p["run"] for p in points][0] == "tiny" and points[1]["runs"][1].endswith("-s1")
    one_stage = [i for i in ids if i.startswith("evaluate:") and i.endswith("/navtest")]
    assert len(one_stage) == len(trains) + 3  # + human, PDM-Closed, constant velocity
    fields = [s for s in steps if s.stage == "fields"]
    assert len(fields) == 3 * 2  # three σ, both splits, shared by every run that needs them


def test_a_two_stage_table_scores_its_rows_on_the_follow_up_split(tmp_path: Path) -> None:
    """tables.toml's main table has `two_stage_split = "navhard"`: the plan renders the
    follow-ups from the curated navtest, caches them and scores every main-table row (and no
    other run) on them."""
    plan = plan_from_toml(EXPERIMENTS_DIR / "paper-cpu.toml")
    steps = {s.id: s for s in expand(plan, Workspace.at(tmp_path))}
    followups = steps["synth-followups:navhard"]
    assert followups.deps == ("curate:world",) and followups.sources == ()
    assert followups.action.kwargs["source_split"] == "navtest"
    assert steps["cache:navhard"].deps == ("synth-followups:navhard",)
    two_stage = sorted(i for i in steps if i.startswith("evaluate:") and i.endswith("/navhard"))
    agents = ["constant-velocity", "human", "pdm-closed"]
    learned = [f"{r}-s{s}" for r in ("ego-mlp", "tiny", "tiny-diffusiondrive",
                                     "tiny-gt-perception", "transfuser")
               for s in (0, 1)]  # fmt: skip
    assert two_stage == sorted(f"evaluate:{r}/navhard" for r in agents + learned)
    assert steps["predict:tiny-s1/navhard"].deps == ("train:tiny-s1", "cache:navhard")
    assert not any(i.startswith("evaluate:tiny-no-flow") and i.endswith("/navhard") for i in steps)


def test_demo_plan_is_small(tmp_path: Path) -> None:
    steps = expand(plan_from_toml(EXPERIMENTS_DIR / "demo.toml"), Workspace.at(tmp_path))
    trains = sorted(s.id for s in steps if s.stage == "train")
    assert trains == ["train:ego-mlp-s0", "train:tiny-diffusiondrive-s0",
                      "train:tiny-gt-perception-s0", "train:tiny-s0"]  # fmt: skip
    assert [s.id for s in steps][:2] == ["synth:world", "curate:world"]


def test_paper_after_the_demo_reuses_the_demos_world_caches_fields_and_shared_runs(
    tmp_path: Path,
) -> None:
    """demo.toml's world is paper-cpu.toml's: every step the two plans share, up to the
    trainings of the demo's runs, has the same parameters and inputs, so `make paper` after
    `make demo` finds them current (only the navhard follow-ups differ: the demo's are smaller)."""
    ws = Workspace.at(tmp_path)
    demo = {s.id: s for s in expand(plan_from_toml(EXPERIMENTS_DIR / "demo.toml"), ws)}
    paper = {s.id: s for s in expand(plan_from_toml(EXPERIMENTS_DIR / "paper-cpu.toml"), ws)}
    shared = [i for i in demo if i in paper and "navhard" not in i]
    for run in ("tiny", "ego-mlp", "tiny-diffusiondrive", "tiny-gt-perception"):
        assert f"train:{run}-s0" in shared and f"evaluate:{run}-s0/navtest" in shared
    assert {"synth:world", "curate:world", "cache:navtrain", "anchors:k20"} <= set(shared)
    for step_id in shared:
        assert demo[step_id].params == paper[step_id].params, step_id
        assert demo[step_id].deps == paper[step_id].deps, step_id
    assert demo["synth:world"].action.kwargs["preview"] == 2  # figures, not a parameter


def test_run_world_flags_replace_the_plans_world_keys(tmp_path: Path) -> None:
    plan = plan_from_toml(EXPERIMENTS_DIR / "demo.toml")
    small = with_world_overrides(plan, ["logs=8", "frames-per-log=40", "cameras=CAM_F0"])
    assert small.world is not None and plan.world is not None
    assert (small.world["logs"], small.world["frames_per_log"]) == (8, 40)
    assert small.world["cameras"] == "CAM_F0" and small.world["seed"] == plan.world["seed"]
    steps = {s.id: s for s in expand(small, Workspace.at(tmp_path))}
    assert steps["synth:world"].params["logs"] == 8
    with pytest.raises(ConfigError, match="KEY one of"):
        with_world_overrides(plan, ["lgos=8"])
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        with_world_overrides(plan, ["logs"])
    no_world = plan_from_toml(EXPERIMENTS_DIR / "paper-cpu-small.toml")
    with pytest.raises(ConfigError, match="makes no world"):
        with_world_overrides(no_world, ["logs=8"])


def test_every_step_action_names_a_function_that_exists(tmp_path: Path) -> None:
    """A renamed stage function fails here, not hours into `make paper`."""
    import importlib
    import inspect

    from flowdrive_pipeline.experiments import actions

    steps = expand(plan_from_toml(EXPERIMENTS_DIR / "paper-cpu.toml"), Workspace.at(tmp_path))
    for target in {s.action.target for s in steps}:
        module, function = target.split(":")
        fn = getattr(importlib.import_module(module), function)
        kwargs = next(s.action.kwargs for s in steps if s.action.target == target)
        inspect.signature(fn).bind(**kwargs)  # every keyword the step passes is accepted
    # train_run's own imports (the one action that is not a stage command)
    from flowdrive_pipeline.train.config import load_experiment
    from flowdrive_pipeline.train.stage import run_train

    inspect.signature(run_train).bind(load_experiment, tmp_path, "run", False)
    assert callable(actions.train_run)


def test_followups_flags_the_plan_does_not_own_are_refused(tmp_path: Path) -> None:
    """`[followups]` sets synth-followups flags; its split names come from the tables and the
    plan, so naming them there (or a typo) fails when the plan is read, not hours later."""
    for key in ("source_split", "group_per_log"):
        path = tmp_path / f"{key}.toml"
        path.write_text(f'[plan]\nname = "x"\ntables = ["main"]\n[followups]\n{key} = 1\n')
        with pytest.raises(ConfigError, match=key):
            plan_from_toml(path)
    path = tmp_path / "ok.toml"
    path.write_text('[plan]\nname = "x"\ntables = ["main"]\n[followups]\ngroups_per_log = 1\n')
    assert plan_from_toml(path).followups == {"groups_per_log": 1}


def test_a_misspelt_world_key_fails_when_the_plan_is_read(tmp_path: Path) -> None:
    """`[world]` holds `flowdrive synth` flags, the scenario rates included; a typo names itself
    and the file in one line before any step runs, instead of failing the synth step."""
    path = tmp_path / "typo.toml"
    path.write_text('[plan]\nname = "x"\ntables = ["main"]\n[world]\ncut_ins_per_minute = 5\n')
    with pytest.raises(ConfigError, match=r"typo\.toml: \[world\] keys \['cut_ins_per_minute'\]"):
        plan_from_toml(path)
    path = tmp_path / "ok.toml"
    path.write_text('[plan]\nname = "x"\ntables = ["main"]\n[world]\nlogs = 2\nno_cameras = true\n'
                    "cut_ins_per_min = 5.5\n")
    assert plan_from_toml(path).world == {"logs": 2, "no_cameras": True, "cut_ins_per_min": 5.5}
    path.write_text('[plan]\nname = "x"\ntables = ["main"]\n')
    assert plan_from_toml(path).world is None  # no [world]: the world must exist already


def test_sensor_ablation_tables_predict_and_score_each_sensor_rows_variants(
    tmp_path: Path,
) -> None:
    """The demo table's `sensor_ablation`: its learned rows that read sensors get a zeroed and a
    shuffled predict + evaluate on navtest; the ego MLP and GT perception (no sensors), the sweep
    and the real-input steps are as before (no `sensors` flag: their records stay current)."""
    from flowdrive_pipeline.report.sensor_ablation import variant_eval_table

    ws = Workspace.at(tmp_path)
    steps = {s.id: s for s in expand(plan_from_toml(EXPERIMENTS_DIR / "demo.toml"), ws)}
    variants = sorted(i for i in steps if "-sensors-" in i)
    assert variants == sorted(f"{stage}:{run}-s0/navtest-sensors-{mode}"
                              for stage in ("predict", "evaluate")
                              for run in ("tiny", "tiny-diffusiondrive")
                              for mode in ("zeroed", "shuffled"))  # fmt: skip
    predict = steps["predict:tiny-s0/navtest-sensors-zeroed"]
    assert predict.action.kwargs["sensors"] == "zeroed"
    assert predict.output == ws.run("tiny-s0").predictions("navtest-sensors-zeroed")
    assert predict.deps == ("train:tiny-s0", "cache:navtest")
    evaluate = steps["evaluate:tiny-s0/navtest-sensors-zeroed"]
    assert evaluate.deps == (predict.id,)
    assert evaluate.action.kwargs["predictions"] == str(predict.output)
    assert evaluate.output == variant_eval_table(ws, "tiny-s0", "navtest", "zeroed")
    assert "sensors" not in steps["predict:tiny-s0/navtest"].action.kwargs


def test_run_epochs_trains_one_row_longer_than_the_plans_epochs(tmp_path: Path) -> None:
    """`[plan] run_epochs` gives a row's runs their own epochs (recorded in the train step's
    experiment); the others keep the plan's; a name that is no row's run is refused."""
    path = tmp_path / "plan.toml"
    path.write_text('[plan]\nname = "x"\ntables = ["demo"]\nepochs = 3\n'
                    "run_epochs = { ego-mlp = 30 }\n")  # fmt: skip
    steps = {s.id: s for s in expand(plan_from_toml(path), Workspace.at(tmp_path))}
    assert steps["train:ego-mlp-s0"].params["experiment"]["train"]["epochs"] == 30
    assert steps["train:tiny-s0"].params["experiment"]["train"]["epochs"] == 3
    path.write_text('[plan]\nname = "x"\ntables = ["demo"]\nrun_epochs = { mlp = 30 }\n')
    with pytest.raises(ConfigError, match=r"plan\.toml: \[plan\] run_epochs names .*'mlp'"):
        plan_from_toml(path)


def test_a_config_moved_to_another_clone_leaves_its_train_steps_params_unchanged(
    tmp_path: Path,
) -> None:
    """The train step records the experiment the config resolves to, not where the file lies:
    the same plan read from another clone (or worktree) finds its runs current."""
    clone = tmp_path / "clone"
    shutil.copytree(EXPERIMENTS_DIR, clone)
    plan = plan_from_toml(EXPERIMENTS_DIR / "demo.toml")
    moved_runs = tuple(replace(r, config=clone / r.config.name) for r in plan.runs)
    ws = Workspace.at(tmp_path / "ws")
    here = {s.id: s for s in expand(plan, ws)}
    moved = {s.id: s for s in expand(replace(plan, runs=moved_runs), ws)}
    assert here.keys() == moved.keys()
    train = "train:tiny-s0"
    assert here[train].action.kwargs["config"] != moved[train].action.kwargs["config"]
    assert here[train].params == moved[train].params and "config" not in here[train].params


def test_a_plans_step_parameters_do_not_depend_on_where_the_workspace_lies(
    tmp_path: Path,
) -> None:
    """A workspace moved or copied elsewhere finds its steps current: no step's parameters
    name a path inside it (the sensor ablations' evaluations read their predict step's file)."""
    plan = plan_from_toml(EXPERIMENTS_DIR / "demo.toml")
    here = {s.id: s for s in expand(plan, Workspace.at(tmp_path / "a"))}
    there = {s.id: s for s in expand(plan, Workspace.at(tmp_path / "elsewhere" / "b"))}
    assert any("sensors-zeroed" in i for i in here) and here.keys() == there.keys()
    for step_id, step in here.items():
        assert step.params == there[step_id].params, step_id
        assert str(tmp_path) not in str(step.params), step_id
