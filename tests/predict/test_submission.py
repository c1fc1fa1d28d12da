"""The submission pickle names exactly navsim's classes and fields (predict/submission.py)."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.predict.submission import (
    SAMPLING_GLOBAL,
    TRAJECTORY_GLOBAL,
    SubmissionInfo,
    load_submission,
    submission_bytes,
)
from tests.navsim.pickle_globals import pickle_globals

POSES = np.random.default_rng(0).normal(size=(2, 8, 3))


def test_opcodes_name_navsims_classes_and_nothing_else() -> None:
    data = submission_bytes(["tokA", "tokB"], POSES, SubmissionInfo())
    assert set(pickle_globals(data)) == {
        TRAJECTORY_GLOBAL,
        SAMPLING_GLOBAL,
        ("numpy.core.multiarray", "_reconstruct"),  # numpy 1.23 (nuPlan's pin) can load it
        ("numpy", "ndarray"),
        ("numpy", "dtype"),
    }
    assert TRAJECTORY_GLOBAL == ("navsim.common.dataclasses", "Trajectory")
    assert SAMPLING_GLOBAL[1] == "TrajectorySampling"


class _Recorder:
    """Stands in for a navsim class on load and records the state BUILD gives it."""

    states: list[tuple[str, dict]] = []

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        _Recorder.states.append((type(self).__name__, state))


def test_objects_are_built_from_navsims_field_names() -> None:
    """NEWOBJ + BUILD with exactly the dataclass fields, in their declaration order."""
    classes = {
        TRAJECTORY_GLOBAL: type("Trajectory", (_Recorder,), {}),
        SAMPLING_GLOBAL: type("TrajectorySampling", (_Recorder,), {}),
    }

    class Loader(pickle.Unpickler):
        def find_class(self, module: str, name: str):  # noqa: ANN202
            return classes.get((module, name)) or super().find_class(module, name)

    _Recorder.states = []
    data = submission_bytes(["tokA"], POSES[:1], SubmissionInfo(team_name="t"))
    sub = Loader(__import__("io").BytesIO(data)).load()
    assert sub["second_stage_predictions"] == [{}]  # navsim writes [dict] even when empty
    names = [(n, list(s)) for n, s in _Recorder.states]
    assert ("Trajectory", ["poses", "trajectory_sampling"]) in names
    sampling = next(s for n, s in _Recorder.states if n == "TrajectorySampling")
    assert sampling == {"num_poses": 8, "time_horizon": 4.0, "interval_length": 0.5}
    assert type(sampling["num_poses"]) is int and type(sampling["time_horizon"]) is float
    trajectory = sub["first_stage_predictions"][0]["tokA"]
    assert trajectory.poses.dtype == np.float32
    np.testing.assert_array_equal(trajectory.poses, POSES[0].astype(np.float32))


def test_layout_round_trip_and_restricted_reader() -> None:
    info = SubmissionInfo(team_name="flowdrive", authors=["a", "b"], email="x@y")
    sub = load_submission(submission_bytes(["tokA", "tokB"], POSES, info))
    assert list(sub) == [
        "team_name",
        "authors",
        "email",
        "institution",
        "country / region",
        "first_stage_predictions",
        "second_stage_predictions",
    ]
    assert sub["authors"] == ["a", "b"] and len(sub["first_stage_predictions"]) == 1
    np.testing.assert_allclose(sub["first_stage_predictions"][0]["tokB"].poses, POSES[1], atol=1e-6)
    evil = pickle.dumps({"x": pickle.Pickler}, protocol=4)
    with pytest.raises(DataError, match="forbidden pickle global"):
        load_submission(evil)


def test_synthetic_tokens_go_to_the_second_stage() -> None:
    synthetic = "0123456789abcdef0"  # 17 hex: a navsim synthetic scene
    sub = load_submission(submission_bytes(["tokA", synthetic], POSES, SubmissionInfo()))
    assert list(sub["first_stage_predictions"][0]) == ["tokA"]
    assert list(sub["second_stage_predictions"][0]) == [synthetic]
