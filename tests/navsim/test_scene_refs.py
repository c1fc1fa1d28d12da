"""A split as refs (`index_split`) is `load_scenes` without the frames: the same scenes, order
and failures; batches of refs load their scenes in the worker, a log parsed once per batch."""

from __future__ import annotations

import dataclasses
import pickle
from pathlib import Path

import pytest

from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.navsim import scene_refs
from flowdrive_pipeline.navsim.logs import write_log
from flowdrive_pipeline.navsim.scene_refs import (
    SceneCut,
    SceneRef,
    index_split,
    scene_batches,
)
from flowdrive_pipeline.navsim.splits import SplitSpec, load_scenes, load_split
from flowdrive_pipeline.workspace import Workspace

from .conftest import make_log_frames

LOGS = ("log_b", "log_a", "log_c")


def _world(workspace: Workspace) -> None:
    """Three test logs of 20 frames: 7 overlapping 4+10 scenes each."""
    for name in LOGS:
        frames = make_log_frames(log_name=name)
        for frame in frames:
            frame["token"] = f"{name}_{frame['token']}"
        write_log(workspace.logs_dir("test") / f"{name}.pkl", frames)


def _break(workspace: Workspace, log: str) -> None:
    path = workspace.logs_dir("test") / f"{log}.pkl"
    path.write_bytes(path.read_bytes()[:200])  # truncated: does not unpickle


def _fields(ref: SceneRef) -> tuple:
    return (ref.token, ref.log_name, ref.map_name, ref.data_split, ref.timestamp,
            ref.previous_token, ref.scene_token, ref.final_token)


def _specs() -> list[SplitSpec]:
    listed = (f"log_c_{9:016x}", f"log_a_{5:016x}", f"log_c_{3:016x}", f"log_a_{5:016x}")
    return [SplitSpec("all", "test"),
            SplitSpec("listed", "test", logs=("log_c", "log_a"), tokens=listed),
            SplitSpec("cut", "test", frame_interval=None, num_history_frames=2,
                      num_future_frames=3, max_scenes=5)]


@pytest.mark.parametrize("which", range(3))
def test_refs_are_the_scenes_of_load_scenes(workspace: Workspace, which: int) -> None:
    _world(workspace)
    spec = _specs()[which]
    scenes = load_scenes(workspace, spec, progress=False)
    refs = index_split(workspace, spec)
    assert [_fields(r) for r in refs] == [_fields(SceneRef.of(s, "")) for s in scenes]
    assert {r.source for r in refs} <= {str(workspace.logs_dir("test") / f"{n}.pkl")
                                         for n in LOGS}


def test_an_unreadable_log_fails_as_in_load_scenes(workspace: Workspace) -> None:
    _world(workspace)
    _break(workspace, "log_a")
    for spec in _specs()[:2]:
        expected: dict[str, str] = {}
        scenes = load_scenes(workspace, spec, progress=False, failures=expected)
        failures: dict[str, str] = {}
        refs = index_split(workspace, spec, failures=failures)
        assert [r.token for r in refs] == [s.token for s in scenes]
        assert failures == expected and failures
        with pytest.raises(DataError) as error:
            load_scenes(workspace, spec, progress=False)
        with pytest.raises(DataError, match="log_a.pkl") as streamed:
            index_split(workspace, spec)
        assert str(streamed.value) == str(error.value)


def test_refs_from_worker_processes_are_the_same(workspace: Workspace) -> None:
    _world(workspace)
    serial = index_split(workspace, _specs()[0])
    pooled = index_split(workspace, _specs()[0],
                         run_kwargs={"backend": "process", "workers": 2, "progress": False})
    assert pooled == serial


def test_batches_are_runs_of_one_log_and_load_each_log_once(
    workspace: Workspace, monkeypatch: pytest.MonkeyPatch
) -> None:
    _world(workspace)
    spec = _specs()[0]
    refs = index_split(workspace, spec)
    batches = scene_batches(refs, SceneCut.of(spec), range(len(refs)), max_scenes=4)
    assert [len(b) for b in batches] == [4, 3] * 3  # 7 scenes per log
    assert all(len({r.source for r in b.refs}) == 1 for b in batches)
    assert [row for b in batches for row in b.rows] == list(range(len(refs)))
    parsed: list[str] = []
    real = scene_refs.parse_log
    monkeypatch.setattr(scene_refs, "parse_log", lambda p: parsed.append(p.name) or real(p))
    scene_refs._cut_log.cache_clear()
    loaded = [scene for b in batches for _, scene, error in b.load() if error is None]
    expected = load_scenes(workspace, spec, progress=False)
    assert [s.token for s in loaded] == [s.token for s in expected]
    assert [f.token for f in loaded[5].frames] == [f.token for f in expected[5].frames]
    assert parsed == ["log_a.pkl", "log_b.pkl", "log_c.pkl"]  # the cache keeps the last logs


def test_a_log_that_breaks_after_indexing_fails_each_of_its_scenes(
    workspace: Workspace, monkeypatch: pytest.MonkeyPatch
) -> None:
    _world(workspace)
    spec = load_split(str(_write_listed(workspace)))
    refs = index_split(workspace, spec)
    (batch,) = scene_batches(refs, SceneCut.of(spec), range(len(refs)))
    scene_refs._cut_log.cache_clear()
    _break(workspace, "log_c")
    calls: list[str] = []
    real = scene_refs.parse_log
    monkeypatch.setattr(scene_refs, "parse_log", lambda p: calls.append(p.name) or real(p))
    results = list(batch.load())
    assert [ref.token for ref, _, _ in results] == [r.token for r in refs]
    assert all(scene is None and "log_c.pkl" in (error or "") for _, scene, error in results)
    assert calls == ["log_c.pkl"]  # parsed once, not once per scene


def test_a_scene_gone_from_its_log_fails_alone(workspace: Workspace) -> None:
    _world(workspace)
    spec = _specs()[0]
    refs = [r for r in index_split(workspace, spec) if r.log_name == "log_b"]
    frames = make_log_frames(log_name="log_b", n=18)  # the last two scenes are gone
    for frame in frames:
        frame["token"] = f"log_b_{frame['token']}"
    write_log(workspace.logs_dir("test") / "log_b.pkl", frames)
    (batch,) = scene_batches(refs, SceneCut.of(spec), range(len(refs)))
    errors = [error for _, _, error in batch.load()]
    assert errors[:5] == [None] * 5
    assert all("no longer in this log" in (e or "") for e in errors[5:]) and len(errors) == 7


def test_refs_and_batches_are_small(workspace: Workspace) -> None:
    """What a stage's parent keeps per scene, and sends per batch, is a fraction of a scene."""
    _world(workspace)
    spec = _specs()[0]
    refs = index_split(workspace, spec)
    scenes = load_scenes(workspace, spec, progress=False)
    (batch, *_) = scene_batches(refs, SceneCut.of(spec), range(len(refs)))
    per_ref = len(pickle.dumps(batch)) / len(batch)
    per_scene = len(pickle.dumps(scenes[: len(batch)])) / len(batch)
    assert per_ref < per_scene / 4
    assert dataclasses.is_dataclass(refs[0]) and not hasattr(refs[0], "frames")


def _write_listed(workspace: Workspace) -> Path:
    from flowdrive_pipeline.navsim.splits import write_split

    path = workspace.raw / "splits" / "only_c.toml"
    write_split(path, SplitSpec("only_c", "test", logs=("log_c",)))
    return path
