"""The orchestration on toy steps that write small files: order, skipping, resume, staleness."""

from __future__ import annotations

from pathlib import Path

import pytest

from flowdrive_pipeline.errors import DataError, StageFailed
from flowdrive_pipeline.experiments.runner import Scheduler, StepOutcome, execute
from flowdrive_pipeline.experiments.state import statuses
from flowdrive_pipeline.experiments.steps import Action, Step

TARGET = "tests.experiments.test_runner:make_artifact"


def make_artifact(out: str, value: str, inputs: list[str], log: str, crash_at: str = "") -> None:
    """A stand-in stage: its artifact is its value plus what it read."""
    with open(log, "a") as f:
        f.write(Path(out).name + "\n")
    if crash_at and Path(crash_at).exists() and Path(crash_at).read_text() == out:
        Path(crash_at).unlink()  # crash once, as a kill mid-sweep would
        raise KeyboardInterrupt
    if value == "bad":
        raise DataError(out, "bad input")
    text = value + "".join(Path(p).read_text() for p in inputs)
    Path(out).write_text(text)


def toy_plan(root: Path, values: dict[str, str] | None = None) -> list[Step]:
    """cache -> fields per point -> train per point and seed: the shape of a sweep."""
    values = values or {}
    log, crash = str(root / "calls.log"), str(root / "crash")

    def step(stage: str, name: str, deps: list[Step]) -> Step:
        out = root / f"{name}.txt"
        value = values.get(name, name)
        kwargs = {"out": str(out), "value": value, "inputs": [str(d.output) for d in deps],
                  "log": log, "crash_at": crash}  # fmt: skip
        return Step(f"{stage}:{name}", stage, out, {"value": value}, Action(TARGET, kwargs),
                    tuple(d.id for d in deps))  # fmt: skip

    cache = step("cache", "cache", [])
    steps = [cache]
    for sigma in ("s10", "s20"):
        fields = step("fields", f"fields-{sigma}", [cache])
        steps.append(fields)
        steps += [step("train", f"train-{sigma}-seed{seed}", [cache, fields]) for seed in (0, 1)]
    return steps


def calls(root: Path) -> list[str]:
    path = root / "calls.log"
    return path.read_text().split() if path.exists() else []


def outputs(root: Path) -> dict[str, str]:
    return {p.name: p.read_text() for p in sorted(root.glob("*.txt"))}


def test_resume_after_a_kill_recomputes_nothing_finished_and_equals_a_clean_run(
    tmp_path: Path,
) -> None:
    interrupted, clean = tmp_path / "interrupted", tmp_path / "clean"
    interrupted.mkdir(), clean.mkdir()
    (interrupted / "crash").write_text(str(interrupted / "train-s20-seed0.txt"))
    with pytest.raises(KeyboardInterrupt):
        execute(toy_plan(interrupted))
    finished = calls(interrupted)[:-1]  # the killed step left no record
    assert "train-s10-seed1.txt" in finished
    (interrupted / "calls.log").unlink()
    outcomes = execute(toy_plan(interrupted))
    assert set(calls(interrupted)).isdisjoint(finished)  # nothing finished was redone
    assert calls(interrupted) == ["train-s20-seed0.txt", "train-s20-seed1.txt"]
    assert sum(o.state == "skipped" for o in outcomes.values()) == len(finished)
    execute(toy_plan(clean))
    assert outputs(interrupted) == outputs(clean)
    assert all(s.state == "current" for s in statuses(toy_plan(interrupted)).values())


def test_a_changed_parameter_names_itself_and_marks_the_readers_stale(tmp_path: Path) -> None:
    execute(toy_plan(tmp_path))
    changed = toy_plan(tmp_path, {"fields-s20": "fields-s20-v2"})
    states = statuses(changed)
    assert states["fields:fields-s20"].state == "stale"
    assert "parameter value" in states["fields:fields-s20"].reasons[0]
    reader = states["train:train-s20-seed0"]
    assert reader.state == "stale" and "input fields:fields-s20 is stale" in reader.reasons
    assert states["train:train-s10-seed0"].state == "current"
    (tmp_path / "calls.log").unlink()
    execute(changed)
    assert calls(tmp_path) == ["fields-s20.txt", "train-s20-seed0.txt", "train-s20-seed1.txt"]


def test_missing_and_hand_edited_artifacts_are_reported(tmp_path: Path) -> None:
    execute(toy_plan(tmp_path))
    (tmp_path / "train-s10-seed0.txt").unlink()
    (tmp_path / "train-s10-seed1.txt").write_text("edited by hand")
    states = statuses(toy_plan(tmp_path))
    assert states["train:train-s10-seed0"].state == "missing"
    assert states["train:train-s10-seed1"].reasons == ("artifact changed since it was recorded",)


def test_a_failed_step_blocks_only_what_reads_it(tmp_path: Path) -> None:
    with pytest.raises(DataError):  # serial, in-process: the error names the file
        make_artifact(str(tmp_path / "x.txt"), "bad", [], str(tmp_path / "log"))
    outcomes = execute(toy_plan(tmp_path, {"fields-s10": "bad"}))
    assert outcomes["fields:fields-s10"].state == "failed"
    assert outcomes["train:train-s10-seed0"].state == "blocked"
    assert outcomes["train:train-s20-seed1"].state == "done"
    assert isinstance(StageFailed("x"), Exception)


def test_a_process_pool_gives_the_same_artifacts(tmp_path: Path) -> None:
    serial, pool = tmp_path / "serial", tmp_path / "pool"
    serial.mkdir(), pool.mkdir()
    execute(toy_plan(serial))
    outcomes = execute(toy_plan(pool), workers=2)
    assert all(o.state == "done" for o in outcomes.values())
    assert outputs(serial).values() and list(outputs(serial).values()) == list(
        outputs(pool).values()
    )


def test_serial_runs_finish_a_point_before_starting_the_next(tmp_path: Path) -> None:
    execute(toy_plan(tmp_path))
    assert calls(tmp_path) == ["cache.txt", "fields-s10.txt", "train-s10-seed0.txt",
                               "train-s10-seed1.txt", "fields-s20.txt", "train-s20-seed0.txt",
                               "train-s20-seed1.txt"]  # fmt: skip


@pytest.mark.slow
def test_ray_tasks_give_the_same_artifacts(tmp_path: Path) -> None:
    ray = pytest.importorskip("ray", reason="ray is an optional extra (pip install '.[ray]')")
    serial, remote = tmp_path / "serial", tmp_path / "ray"
    serial.mkdir(), remote.mkdir()
    execute(toy_plan(serial))
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             runtime_env={"env_vars": {"PYTHONPATH": str(Path(__file__).parents[2])}})
    try:
        outcomes = execute(toy_plan(remote), backend="ray")
    finally:
        ray.shutdown()
    assert all(o.state == "done" for o in outcomes.values())
    assert list(outputs(serial).values()) == list(outputs(remote).values())


def test_the_state_manifest_lists_points_runs_and_step_states(tmp_path: Path) -> None:
    import json

    from flowdrive_pipeline.experiments.grid import parse_grid
    from flowdrive_pipeline.experiments.plan import Plan, SweepSpec
    from flowdrive_pipeline.experiments.state import StateManifest

    grid = parse_grid(["--sigma", "10", "20"])
    plan = Plan("p", seeds=(0, 1), sweep=SweepSpec(Path("tiny.toml"), grid))
    steps = toy_plan(tmp_path)
    paths = [tmp_path / "experiments" / "state.json", tmp_path / "sweeps" / "sweep.json"]
    state = StateManifest(paths, plan, steps)
    outcomes = execute(steps[:1], on_update=state.update)
    for path in paths:  # both copies, rewritten after every step
        body = json.loads(path.read_text())
        assert [p["runs"] for p in body["points"]][1] == [
            "sweep-s20-e1-klat1-klon10-s0", "sweep-s20-e1-klat1-klon10-s1"]
        states = {s["id"]: s["state"] for s in body["steps"]}
        assert states["cache:cache"] == outcomes["cache:cache"].state == "done"
        assert states["train:train-s20-seed1"] == "pending"


def test_a_new_world_made_outside_the_plan_marks_its_readers_stale(tmp_path: Path) -> None:
    """`make demo` makes and curates the world before `flowdrive run`: the steps reading it list
    it as a source, so a world rebuilt with other settings reruns everything downstream."""
    from dataclasses import replace

    from flowdrive_pipeline.manifest import Manifest

    world = tmp_path / "raw"
    Manifest(stage="synth", params={"seed": 0}).write(world)

    def plan() -> list[Step]:
        cache, *rest = toy_plan(tmp_path)
        reads = {**cache.action.kwargs, "inputs": [str(world / "manifest.json")]}
        return [replace(cache, action=Action(TARGET, reads), sources=(world,)), *rest]

    execute(plan())
    assert all(s.state == "current" for s in statuses(plan()).values())
    Manifest(stage="synth", params={"seed": 0, "builder": "10"}).write(world)
    states = statuses(plan())
    assert states["cache:cache"].reasons == ("input source:raw changed",)
    assert all(s.state == "stale" for s in states.values())
    (tmp_path / "calls.log").unlink()
    execute(plan())
    assert len(calls(tmp_path)) == len(plan())


def test_evaluations_into_one_folder_never_run_side_by_side(tmp_path: Path) -> None:
    """evaluate locks its run's eval/ folder: the scheduler starts one evaluation per folder at
    a time (a second beside it would fail with StoreLocked), other steps beside it."""
    def evaluation(name: str, folder: str) -> Step:
        out = tmp_path / folder / f"{name}.parquet"
        return Step(f"evaluate:{folder}/{name}", "evaluate", out, {}, Action(TARGET, {}))

    steps = [evaluation("navtest", "a"), evaluation("navhard", "a"), evaluation("navtest", "b"),
             Step("fields:x", "fields", tmp_path / "x", {}, Action(TARGET, {}))]  # fmt: skip
    scheduler = Scheduler(steps, None)
    first = [s.id for s in scheduler.ready()]
    assert first == ["evaluate:a/navtest", "evaluate:b/navtest", "fields:x"]
    scheduler.running.update(first)
    assert scheduler.ready() == []  # a/navhard waits for a/navtest
    scheduler.finish("evaluate:a/navtest", StepOutcome("done"))
    assert [s.id for s in scheduler.ready()] == ["evaluate:a/navhard"]


def test_a_parameter_new_to_the_code_at_its_neutral_value_keeps_old_records_current(
    tmp_path: Path,
) -> None:
    """A record written before `model.loss.driven` existed stays current while the plan holds
    0.0 (what the code did before it); any other value, or a changed recorded one, is stale."""
    from flowdrive_pipeline.experiments import steps

    def plan(driven: float | None) -> list[Step]:
        toy = toy_plan(tmp_path)
        if driven is not None:
            for step in toy:
                step.params["experiment"] = {"model": {"loss": {"driven": driven}}}
        return toy

    execute(plan(None))  # records without the parameter
    assert all(s.state == "current" for s in statuses(plan(0.0)).values())
    stale = statuses(plan(48.0))["cache:cache"]
    assert stale.state == "stale"
    assert "parameter experiment.model.loss.driven: null -> 48.0" in stale.reasons
    assert "model.loss.driven" in steps.NEUTRAL_NEW_PARAMETERS


def test_a_record_naming_what_is_no_parameter_stays_current(tmp_path: Path) -> None:
    """Records written while an argument that says where, not what (steps.NOT_PARAMS: here the
    predictions file a sensor ablation's evaluation reads) was a parameter stay current."""
    import json

    from flowdrive_pipeline.experiments import steps

    toy = toy_plan(tmp_path)
    execute(toy)
    record_file = steps.record_path(toy[0].output)
    record = json.loads(record_file.read_text())
    record["params"]["predictions"] = "/elsewhere/runs/r/predictions/navtest.parquet"
    record_file.write_text(json.dumps(record))
    assert statuses(toy_plan(tmp_path))["cache:cache"].state == "current"
    record["params"]["value"] = "changed"
    record_file.write_text(json.dumps(record))
    assert statuses(toy_plan(tmp_path))["cache:cache"].state == "stale"
