"""navsim's leaderboard submission pickle, written without importing navsim or nuPlan.

navsim `planning/script/run_create_submission_pickle.py` pickles

    {"team_name", "authors", "email", "institution", "country / region",
     "first_stage_predictions": [{token: Trajectory}],
     "second_stage_predictions": [{token: Trajectory}]}

with `navsim.common.dataclasses.Trajectory(poses (8, 3) float32, trajectory_sampling)` and nuPlan's
`nuplan.planning.simulation.trajectory.trajectory_sampling.TrajectorySampling(num_poses=8,
time_horizon=4.0, interval_length=0.5)`. Both are plain dataclasses, so the standard pickle of
one is: class by name, NEWOBJ, then BUILD with its `__dict__`. We build the same opcodes from two
stand-in classes whose *names* are written as navsim's and nuPlan's (navsim/foreign_pickle.py),
so the file unpickles into navsim's own classes where navsim is installed:

    data = submission_bytes(tokens, poses, SubmissionInfo(team_name="flowdrive"))

Arrays are written under `numpy.core.multiarray` (foreign_pickle: nuPlan pins numpy 1.23).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flowdrive_pipeline.navsim.foreign_pickle import foreign_dumps, foreign_loads
from flowdrive_pipeline.navsim.synthetic import is_synthetic_token

TRAJECTORY_GLOBAL = ("navsim.common.dataclasses", "Trajectory")
SAMPLING_GLOBAL = (
    "nuplan.planning.simulation.trajectory.trajectory_sampling",
    "TrajectorySampling",
)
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


SUBMISSION_NAMES = {Trajectory: TRAJECTORY_GLOBAL, TrajectorySampling: SAMPLING_GLOBAL}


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
    return foreign_dumps(submission_dict(tokens, poses, info), SUBMISSION_NAMES, protocol=4)


def load_submission(data: bytes) -> dict[str, Any]:
    """A submission pickle's dict, trajectories as stand-ins (`.poses`, `.trajectory_sampling`),
    read without navsim through the restricted unpickler (DataError on any other class)."""
    return foreign_loads(data, SUBMISSION_NAMES, "<submission>")
