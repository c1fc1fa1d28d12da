"""navsim's leaderboard submission pickle, written without importing navsim or nuPlan.

navsim `planning/script/run_create_submission_pickle.py` pickles

    {"team_name", "authors", "email", "institution", "country / region",
     "first_stage_predictions": [{token: Trajectory}],
     "second_stage_predictions": [{token: Trajectory}]}

with `navsim.common.dataclasses.Trajectory(poses (8, 3) float32, trajectory_sampling)` and nuPlan's
`nuplan.planning.simulation.trajectory.trajectory_sampling.TrajectorySampling(num_poses=8,
time_horizon=4.0, interval_length=0.5)`. Both are plain dataclasses, so the standard pickle of
one is: class by name, NEWOBJ, then BUILD with its `__dict__`. We build the same opcodes from two
stand-in classes whose *names* are written as navsim's and nuPlan's (`_SubmissionPickler`), so
the file unpickles into navsim's own classes where navsim is installed:

    data = submission_bytes(tokens, poses, SubmissionInfo(team_name="flowdrive"))

Arrays are written under `numpy.core.multiarray` (nuPlan pins numpy 1.23, which has no
`numpy._core`; numpy 2 still resolves the old name).
"""

from __future__ import annotations

import io
import pickle
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flowdrive_pipeline.navsim.synthetic import is_synthetic_token

TRAJECTORY_GLOBAL = ("navsim.common.dataclasses", "Trajectory")
SAMPLING_GLOBAL = (
    "nuplan.planning.simulation.trajectory.trajectory_sampling",
    "TrajectorySampling",
)
# numpy 2 names its pickle helpers numpy._core.*; numpy 1.x only knows numpy.core.*
_NUMPY_MODULES = {
    "numpy._core.multiarray": "numpy.core.multiarray",
    "numpy._core": "numpy.core",
}
POSE_INTERVAL, NUM_POSES = 0.5, 8  # navsim's default TrajectorySampling(time_horizon=4, 0.5)


class TrajectorySampling:
    """Pickled as nuPlan's TrajectorySampling: the same attribute names and values that
    nuPlan's `__post_init__` leaves (int num_poses, float horizon and interval)."""

    def __init__(self, num_poses: int, interval_length: float) -> None:
        self.num_poses = int(num_poses)
        self.time_horizon = float(num_poses * interval_length)
        self.interval_length = float(interval_length)


class Trajectory:
    """Pickled as navsim's Trajectory(poses, trajectory_sampling)."""

    def __init__(self, poses: np.ndarray, sampling: TrajectorySampling) -> None:
        self.poses = np.ascontiguousarray(poses, np.float32)
        self.trajectory_sampling = sampling


_FOREIGN_NAMES = {Trajectory: TRAJECTORY_GLOBAL, TrajectorySampling: SAMPLING_GLOBAL}


class _SubmissionPickler(pickle._Pickler):  # the pure-Python pickler lets us name globals
    """Writes the stand-in classes (and numpy 2's helpers) under the names navsim expects."""

    def save_global(self, obj: Any, name: str | None = None) -> None:
        target = _FOREIGN_NAMES.get(obj)
        if target is None:
            module = getattr(obj, "__module__", None)
            if module in _NUMPY_MODULES:
                target = (_NUMPY_MODULES[module], name or obj.__qualname__)
        if target is None:
            super().save_global(obj, name)
            return
        module_name, qualname = target
        self.save(module_name)
        self.save(qualname)
        self.write(pickle.STACK_GLOBAL)
        self.memoize(obj)


@dataclass(frozen=True)
class SubmissionInfo:
    """The submission's header fields (navsim default_run_create_submission_pickle.yaml)."""

    team_name: str = "flowdrive"
    authors: list[str] = field(default_factory=lambda: ["anonymous"])
    email: str = ""
    institution: str = ""
    country: str = ""


def submission_dict(tokens: list[str], poses: np.ndarray, info: SubmissionInfo) -> dict[str, Any]:
    """(T, 8, 3) selected ego-frame poses -> navsim's submission layout with stand-ins.
    Synthetic (17-hex) scenes are stage two, the rest stage one (run_create_submission_pickle:
    `tokens_stage_one` / `reactive_tokens_stage_two`)."""
    sampling = TrajectorySampling(NUM_POSES, POSE_INTERVAL)

    def trajectories(items: dict[str, np.ndarray]) -> dict[str, Trajectory]:
        return {tok: Trajectory(p, sampling) for tok, p in items.items()}

    pairs = list(zip(tokens, poses, strict=True))
    first = {t: p for t, p in pairs if not is_synthetic_token(t)}
    second_stage = {t: p for t, p in pairs if is_synthetic_token(t)}
    return {
        "team_name": info.team_name,
        "authors": list(info.authors),
        "email": info.email,
        "institution": info.institution,
        "country / region": info.country,
        "first_stage_predictions": [trajectories(first)],
        "second_stage_predictions": [trajectories(second_stage)],
    }


def submission_bytes(tokens: list[str], poses: np.ndarray, info: SubmissionInfo) -> bytes:
    """The pickle file's bytes (protocol 4)."""
    buffer = io.BytesIO()
    _SubmissionPickler(buffer, protocol=4).dump(submission_dict(tokens, poses, info))
    return buffer.getvalue()


class _SubmissionUnpickler(pickle.Unpickler):
    """Reads a submission without navsim: navsim's and nuPlan's classes become the stand-ins;
    nothing else but numpy's array helpers may be named (a restricted unpickler)."""

    def find_class(self, module: str, name: str) -> Any:
        for cls, target in _FOREIGN_NAMES.items():
            if (module, name) == target:
                return cls
        if (module, name) in {
            ("numpy.core.multiarray", "_reconstruct"),
            ("numpy._core.multiarray", "_reconstruct"),
        }:
            return _reconstruct()
        if (module, name) in {("numpy", "ndarray"), ("numpy", "dtype")}:
            return getattr(np, name)
        raise pickle.UnpicklingError(f"submission pickle names {module}.{name}: not allowed")


def _reconstruct() -> Any:
    from numpy._core.multiarray import _reconstruct as helper

    return helper


def load_submission(data: bytes) -> dict[str, Any]:
    """A submission pickle's dict, trajectories as stand-ins (`.poses`, `.trajectory_sampling`)."""
    return _SubmissionUnpickler(io.BytesIO(data)).load()
