from __future__ import annotations

import os
import pickle
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.navsim.logs import (
    Interner,
    cut_scenes,
    log_paths,
    log_scenes,
    parse_frame,
    read_log,
    write_log,
)
from flowdrive_pipeline.workspace import Workspace
from tests.navsim.pickle_globals import pickle_globals

from .conftest import make_log_frames

LOG = "2021.05.12.22.00.38_veh-35_01008_01518"


def _write(workspace: Workspace, frames: list[dict], name: str = LOG) -> Path:
    path = workspace.logs_dir("trainval") / f"{name}.pkl"
    write_log(path, frames)
    return path


def test_frames_parse_pose_dynamics_and_alias(workspace: Workspace) -> None:
    frames = read_log(_write(workspace, make_log_frames()))
    assert len(frames) == 20
    f3 = frames[3]
    assert f3.token == f"{3:016x}" and f3.timestamp == 1_620_857_001_500_000
    assert f3.map_name == "us-nv-las-vegas-strip"
    np.testing.assert_allclose(f3.ego.pose, [10 + 6 * np.cos(0.3), 20 + 6 * np.sin(0.3), 0.3])
    np.testing.assert_allclose(f3.ego.velocity, [4.0, 0.0])
    np.testing.assert_allclose(f3.ego.acceleration, [0.1, 0.0])
    assert f3.roadblock_ids == (10, 20, 11) and f3.traffic_lights == ((100, False),)
    assert f3.annotations.boxes.shape == (1, 7) and f3.annotations.names == ("vehicle",)
    assert f3.cameras["CAM_F0"].data_path.endswith(f"CAM_F0/{3:016x}.jpg")
    np.testing.assert_allclose(f3.lidar2ego[:3, 3], [1.5, 0.0, 1.8])


def test_scenes_overlapping_every_frame(workspace: Workspace) -> None:
    scenes = log_scenes(_write(workspace, make_log_frames()), 4, 10, frame_interval=1)
    # windows of 14 frames starting at 0..6
    assert [s.token for s in scenes] == [f"{i + 3:016x}" for i in range(7)]
    first = scenes[0]
    assert first.data_split == "trainval" and first.log_name == LOG and first.num_future == 10
    # straight driving along the heading: the future is (2k, 0, 0) in the ego frame
    expected = np.stack([2.0 * np.arange(1, 9), np.zeros(8), np.zeros(8)], -1)
    np.testing.assert_allclose(first.future_trajectory(8), expected, atol=1e-9)
    np.testing.assert_allclose(first.past_trajectory()[:, 0], [-6.0, -4.0, -2.0, 0.0], atol=1e-9)
    assert first.previous_token == f"{2:016x}"


def test_non_overlapping_and_strided_scenes(workspace: Workspace) -> None:
    path = _write(workspace, make_log_frames())
    assert [s.token for s in log_scenes(path, 4, 10, frame_interval=None)] == [f"{3:016x}"]
    assert [s.token for s in log_scenes(path, 2, 3, frame_interval=None)] == [
        f"{i:016x}" for i in (1, 6, 11, 16)
    ]
    assert [s.token for s in log_scenes(path, 4, 10, frame_interval=3)] == [
        f"{i:016x}" for i in (3, 6, 9)
    ]


def test_previous_token_needs_a_frame_half_a_second_earlier(workspace: Workspace) -> None:
    frames = make_log_frames()
    for i, frame in enumerate(frames):
        frame["timestamp"] += 2_000_000 * (i >= 5)  # a 2.5 s gap between frames 4 and 5
    scenes = log_scenes(_write(workspace, frames), 1, 2, frame_interval=1)
    by_token = {s.token: s for s in scenes}
    assert by_token[f"{0:016x}"].previous_token is None  # first frame of the log
    assert by_token[f"{5:016x}"].previous_token is None  # gap
    assert by_token[f"{6:016x}"].previous_token == f"{5:016x}"


def test_scenes_without_route_are_dropped(workspace: Workspace) -> None:
    path = _write(workspace, make_log_frames(no_route=(4, 5)))
    tokens = [s.token for s in log_scenes(path, 4, 10, frame_interval=1)]
    assert tokens == [f"{i:016x}" for i in (3, 6, 7, 8, 9)]
    all_scenes = cut_scenes(read_log(path), "trainval", 4, 10, 1, has_route=False)
    assert len(all_scenes) == 7


def test_missing_key_and_unknown_map_are_data_errors(workspace: Workspace) -> None:
    frames = make_log_frames()
    del frames[7]["ego_dynamic_state"]
    path = _write(workspace, frames)
    with pytest.raises(DataError, match="frame 7: missing key 'ego_dynamic_state'") as err:
        read_log(path)
    assert LOG in str(err.value)
    path = _write(workspace, make_log_frames(map_location="atlantis"), name="other")
    with pytest.raises(DataError, match="unknown map_location 'atlantis'"):
        read_log(path)


def test_written_log_is_numpy_1_readable_and_loads_back_equal(workspace: Workspace) -> None:
    """navsim's numpy 1.x has no `numpy._core` (the names numpy 2 pickles under): the log names
    numpy 1's globals only, and plain `pickle.load` gives the frames back."""
    frames = make_log_frames(n=3)
    data = _write(workspace, frames).read_bytes()
    assert {module for module, _ in pickle_globals(data)} <= {"numpy", "numpy.core.multiarray"}
    assert b"numpy._core" not in data
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy 2 warns on some numpy.core names, not these
        back = pickle.loads(data)
    assert back[1].keys() == frames[1].keys() and back[1]["token"] == frames[1]["token"]
    np.testing.assert_array_equal(back[2]["anns"]["gt_boxes"], frames[2]["anns"]["gt_boxes"])
    assert read_log(workspace.logs_dir("trainval") / f"{LOG}.pkl")[2].token == frames[2]["token"]


def test_cache_rereads_a_rewritten_log(workspace: Workspace) -> None:
    path = _write(workspace, make_log_frames(n=20))
    assert len(read_log(path)) == 20
    assert read_log(path) is read_log(path)  # parsed once
    path.write_bytes(pickle.dumps(make_log_frames(n=16)))
    stat = path.stat()
    os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000))
    assert len(read_log(path)) == 16


def test_log_paths(workspace: Workspace) -> None:
    _write(workspace, make_log_frames(n=1), name="b")
    _write(workspace, make_log_frames(n=1), name="a")
    logs_dir = workspace.logs_dir("trainval")
    assert [p.stem for p in log_paths(logs_dir)] == ["a", "b"]
    with pytest.raises(DataError, match="logs not found: c.pkl"):
        log_paths(logs_dir, ["a", "c"])


class _NoSharing(Interner):
    """Every value its own object, as the frames were parsed without an interner."""

    def array(self, value: Any, *shape: int) -> np.ndarray:
        return np.array(value, dtype=np.float64).reshape(shape)

    def value(self, value: Any) -> Any:
        return value


def test_a_logs_frames_share_their_equal_calibrations_read_only(workspace: Workspace) -> None:
    raw = make_log_frames()
    frames = read_log(_write(workspace, raw))
    first, last = frames[0].cameras["CAM_F0"], frames[-1].cameras["CAM_F0"]
    assert first.intrinsic is last.intrinsic and frames[0].lidar2ego is frames[-1].lidar2ego
    assert frames[2].traffic_lights == ((100, True),)  # the light alternates frame by frame
    assert frames[2].traffic_lights is frames[4].traffic_lights
    with pytest.raises(ValueError, match="read-only"):
        first.intrinsic[0, 0] = 1.0
    # the same values as frames parsed one by one, each with its own objects
    unshared = [parse_frame(r, Path("log.pkl"), _NoSharing()) for r in raw]
    for shared, alone in zip(frames, unshared, strict=True):
        assert repr(shared) == repr(alone)
