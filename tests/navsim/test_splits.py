from __future__ import annotations

from pathlib import Path

import pytest

from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.navsim.logs import write_log
from flowdrive_pipeline.navsim.splits import (
    SplitSpec,
    load_scenes,
    load_split,
    read_split,
    workspace_split_path,
    write_split,
)
from flowdrive_pipeline.workspace import Workspace

from .conftest import make_log_frames


def _world(workspace: Workspace) -> None:
    """Two test logs of 20 frames: 7 overlapping 4+10 scenes each."""
    for name in ("log_b", "log_a"):
        frames = make_log_frames(log_name=name)
        for frame in frames:
            frame["token"] = f"{name}_{frame['token']}"
        write_log(workspace.logs_dir("test") / f"{name}.pkl", frames)


def test_committed_splits_parse() -> None:
    navtrain = load_split("navtrain")
    assert (navtrain.data_split, navtrain.tokens, navtrain.logs) == ("trainval", None, None)
    assert (navtrain.num_history_frames, navtrain.num_future_frames) == (4, 10)
    assert navtrain.frame_interval == 1
    assert load_split("navtest").data_split == "test"
    navmini = load_split("navmini")
    assert navmini.data_split == "mini" and navmini.frame_interval is None


def test_all_scenes_in_log_then_time_order(workspace: Workspace) -> None:
    _world(workspace)
    scenes = load_scenes(workspace, "navtest")
    assert len(scenes) == 14
    assert scenes[0].token == f"log_a_{3:016x}" and scenes[7].token == f"log_b_{3:016x}"
    assert scenes[0].data_split == "test"


def test_workspace_split_wins_and_selects_tokens_in_listed_order(workspace: Workspace) -> None:
    _world(workspace)
    tokens = (f"log_b_{5:016x}", f"log_a_{9:016x}")
    spec = SplitSpec("navtest", "test", logs=("log_a", "log_b"), tokens=tokens, frame_interval=1)
    write_split(workspace_split_path(workspace, "navtest"), spec)
    loaded = load_split("navtest", workspace)
    assert loaded.tokens == tokens and loaded.logs == ("log_a", "log_b")
    assert [s.token for s in load_scenes(workspace, "navtest")] == list(tokens)


def test_unknown_token_or_split_is_data_error(workspace: Workspace) -> None:
    _world(workspace)
    path = workspace_split_path(workspace, "bad")
    write_split(path, SplitSpec("bad", "test", tokens=(f"log_a_{5:016x}", "nope")))
    with pytest.raises(DataError, match="1 tokens are not scenes of data split 'test', e.g. nope"):
        load_scenes(workspace, "bad")
    with pytest.raises(DataError, match="unknown split 'nosuch'"):
        load_split("nosuch", workspace)


def test_round_trip_none_interval_and_bad_values(tmp_path: Path) -> None:
    spec = SplitSpec("x", "mini", frame_interval=None, has_route=False, description='a "q"')
    write_split(tmp_path / "x.toml", spec)
    back = read_split(tmp_path / "x.toml")
    assert back.frame_interval is None and back.has_route is False and back.description == 'a "q"'
    (tmp_path / "y.toml").write_text('[split]\ndata_split = "mini"\nframe_interval = 0\n')
    with pytest.raises(DataError, match="frame_interval must be"):
        read_split(tmp_path / "y.toml")
    (tmp_path / "z.toml").write_text('[split]\ndata_split = "mini"\ntoken = ["a"]\n')
    with pytest.raises(DataError, match="unknown keys"):
        read_split(tmp_path / "z.toml")
