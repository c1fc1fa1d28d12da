"""Scenario tags on hand-built logs whose answer is known, and the world's scenarios file."""

from __future__ import annotations

import numpy as np
import pytest

from flowdrive_pipeline.geometry import global_to_local
from flowdrive_pipeline.navsim.scenarios import read_scenario_tags, write_scenario_tags
from flowdrive_pipeline.navsim.scene import Annotations, EgoStatus, Frame
from flowdrive_pipeline.navsim.splits import load_split
from flowdrive_pipeline.synth.map.town import build_network
from flowdrive_pipeline.synth.output.tags import TAGS, LogView, log_scene_tags, scene_tags
from flowdrive_pipeline.workspace import Workspace

NETWORK = build_network("sg-one-north")
LANE = next(s for s in NETWORK.lanes if s.right is not None and s.line.length > 150.0)
NEIGHBOUR = NETWORK.segments[LANE.right]
T = 14  # frames: 4 history + 10 future; the scene's current frame is index 3
CURRENT = 3


def _pose(lane, s: float, lateral: float = 0.0) -> np.ndarray:
    x, y, h = lane.line.pose_at(s)
    return np.array([x - lateral * np.sin(h), y + lateral * np.cos(h), h])


def _frames(
    ego_s: np.ndarray,
    agents: list[tuple[str, list[np.ndarray | None], list[float]]],
    size: dict[str, tuple[float, float]] | None = None,
    ego_lateral: np.ndarray | None = None,
) -> list[Frame]:
    """Frames with the ego at stations `ego_s` (T,) of LANE (`ego_lateral` (T,) m to its left)
    and agents given as (name, global pose per frame or None, speed per frame)."""
    size = {"vehicle": (4.5, 1.9), "pedestrian": (0.7, 0.7), "traffic_cone": (0.4, 0.4)} | (
        size or {}
    )
    frames = []
    for t in range(T):
        ego = _pose(LANE, float(ego_s[t]), 0.0 if ego_lateral is None else float(ego_lateral[t]))
        rows, names, vel, tracks = [], [], [], []
        for k, (name, poses, speeds) in enumerate(agents):
            if poses[t] is None:
                continue
            local = global_to_local(poses[t], ego)
            rows.append([local[0], local[1], 0.8, *size[name], 1.6, local[2]])
            names.append(name)
            vel.append([speeds[t], 0.0, 0.0])
            tracks.append(f"track{k}")
        ann = Annotations(
            np.array(rows).reshape(-1, 7),
            tuple(names),
            np.array(vel).reshape(-1, 3),
            tuple(tracks),
        )
        speed = float(ego_s[min(t + 1, T - 1)] - ego_s[max(t - 1, 0)]) / 1.0
        frames.append(
            Frame(
                f"tok{t}",
                t * 500_000,
                "log",
                "scene",
                NETWORK.location,
                (LANE.group,),
                (),
                EgoStatus(ego, np.array([speed, 0.0]), np.zeros(2), np.array([0, 1, 0, 0])),
                ann,
                None,
            )
        )
    return frames


def _tags(frames: list[Frame]) -> list[str]:
    return scene_tags(LogView.of(frames, NETWORK), CURRENT)


MOVING = 20.0 + 4.0 * np.arange(T)  # 8 m/s


def test_nothing_happening_is_cruise_or_stop() -> None:
    assert _tags(_frames(MOVING, [])) == ["cruise"]
    assert _tags(_frames(np.full(T, 30.0), [])) == ["stop"]


def test_cut_in_from_the_neighbouring_lane_ahead() -> None:
    def car(lateral_at: list[float]) -> tuple:
        poses = [_pose(LANE, 32.0 + 4.0 * t, lateral_at[t]) for t in range(T)]
        return ("vehicle", poses, [8.0] * T)

    stays = [-3.5] * T
    cuts = [-3.5] * 5 + [-2.8, -1.6, -0.6, 0.0] + [0.0] * (T - 9)
    assert "cut_in" not in _tags(_frames(MOVING, [car(stays)]))
    assert "cut_in" in _tags(_frames(MOVING, [car(cuts)]))


HARD_STOP = [8.0, 8.0, 8.0, 8.0, 8.0, 5.5, 3.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # frames 4-7


def _car_at_speeds(lane, speeds: list[float]) -> tuple:
    """A vehicle on `lane` from station 40 m driving `speeds` (T,): 20 m ahead at frame 4."""
    s = 40.0 + 0.5 * np.concatenate([[0.0], np.cumsum(speeds[:-1])])
    return ("vehicle", [_pose(lane, float(v)) for v in s], speeds)


def test_lead_brake_needs_hard_braking() -> None:
    gentle = [8.0, 8.0, 8.0, 8.0, 7.6, 7.2, 6.8, 6.4, 6.0, 5.6, 5.2, 4.8, 4.4, 4.0]
    assert "lead_brake" not in _tags(_frames(MOVING, [_car_at_speeds(LANE, gentle)]))
    assert "lead_brake" in _tags(_frames(MOVING, [_car_at_speeds(LANE, HARD_STOP)]))


def test_lead_brake_in_the_lane_the_ego_changes_to() -> None:
    """A car braking hard in the neighbouring lane (frames 4-7) leads the ego only if the ego
    moves into that lane in the window: here its centre gets there after the braking."""
    braking = _car_at_speeds(NEIGHBOUR, HARD_STOP)
    changes = np.array([0.0] * 5 + [-0.5, -1.5, -2.5, -3.2] + [-3.5] * (T - 9))
    assert "lead_brake" not in _tags(_frames(MOVING, [braking]))
    tags = _tags(_frames(MOVING, [braking], ego_lateral=changes))
    assert "lead_brake" in tags and "lane_change" in tags


def test_jaywalker_and_the_parked_car_hiding_it() -> None:
    # crossing the ego's lane 25 m ahead of the current frame's ego, from the right kerb
    lateral = np.linspace(-5.5, 2.0, T)
    walker = ("pedestrian", [_pose(LANE, 57.0, float(d)) for d in lateral], [1.5] * T)
    on_sidewalk = ("pedestrian", [_pose(LANE, 57.0, -9.0)] * T, [0.0] * T)
    assert "jaywalker" not in _tags(_frames(MOVING, [on_sidewalk]))
    seen = _tags(_frames(MOVING, [walker]))
    assert "jaywalker" in seen and "occluded_pedestrian" not in seen
    # standing in the parking strip behind a parked car in the sight line, then stepping out
    out = np.concatenate([[-6.5] * 5, np.linspace(-6.0, 0.0, T - 5)])
    hidden_walker = ("pedestrian", [_pose(LANE, 58.0, float(d)) for d in out], [1.5] * T)
    parked = ("vehicle", [_pose(LANE, 54.5, -6.2)] * T, [0.0] * T)
    hidden = _tags(_frames(MOVING, [hidden_walker, parked]))
    assert "jaywalker" in hidden and "occluded_pedestrian" in hidden


def test_blocked_lane_by_cones_or_a_standing_car_but_not_a_queue() -> None:
    cone = ("traffic_cone", [_pose(LANE, 60.0)] * T, [0.0] * T)
    assert "blocked_lane" in _tags(_frames(MOVING, [cone]))
    standing = ("vehicle", [_pose(LANE, 70.0)] * T, [0.0] * T)
    assert "blocked_lane" in _tags(_frames(MOVING, [standing]))
    # a queue at the stop line waits for the light: not a blockage
    at_line = ("vehicle", [_pose(LANE, LANE.stop_s - 3.0)] * T, [0.0] * T)
    behind = ("vehicle", [_pose(LANE, LANE.stop_s - 10.0)] * T, [0.0] * T)
    far = np.full(T, LANE.stop_s - 50.0)
    assert "blocked_lane" not in _tags(_frames(far, [at_line, behind]))


def test_carpark_exit_and_ego_lane_change() -> None:
    lateral = [-3.0] * 5 + [-2.6, -1.8, -1.0, -0.4, 0.0] + [0.0] * (T - 10)
    leaving = ("vehicle", [_pose(NEIGHBOUR, 50.0 + t, lateral[t]) for t in range(T)], [2.0] * T)
    assert "carpark_exit" in _tags(_frames(MOVING, [leaving]))
    parked = ("vehicle", [_pose(NEIGHBOUR, 50.0, -3.0)] * T, [0.0] * T)
    assert "carpark_exit" not in _tags(_frames(MOVING, [parked]))


def test_log_tags_cover_every_scene_with_known_tags() -> None:
    frames = _frames(MOVING, [])
    tags = log_scene_tags(frames, NETWORK)
    assert list(tags) == ["tok3"]  # 14 frames: one scene
    assert all(set(t) <= set(TAGS) for t in tags.values())


def test_scenarios_file_round_trip_and_absent(tmp_path) -> None:
    ws = Workspace.at(tmp_path / "data")
    assert read_scenario_tags(ws) == {}  # real NAVSIM data: no file
    write_scenario_tags(ws, {"b": ["cruise"], "a": ["cut_in", "turn"]})
    assert read_scenario_tags(ws) == {"a": ["cut_in", "turn"], "b": ["cruise"]}


def test_world_tags_every_split_scene(metric_world: Workspace) -> None:
    tags = read_scenario_tags(metric_world)
    for name in ("navtrain", "navtest"):
        spec = load_split(name, metric_world)
        assert spec.tokens and set(spec.tokens) <= set(tags)
    assert set(tags) and all(t and set(t) <= set(TAGS) for t in tags.values())


@pytest.mark.parametrize("bad", ["token", "tags"])
def test_scenarios_file_missing_a_column_is_a_clear_error(tmp_path, bad: str) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    from flowdrive_pipeline.errors import DataError
    from flowdrive_pipeline.navsim.scenarios import scenario_tags_path

    ws = Workspace.at(tmp_path / "data")
    path = scenario_tags_path(ws)
    path.parent.mkdir(parents=True)
    cols = {"token": ["a"], "tags": [["cruise"]]}
    cols.pop(bad)
    pq.write_table(pa.table(cols), path)
    with pytest.raises(DataError, match="scenarios.parquet"):
        read_scenario_tags(ws)
