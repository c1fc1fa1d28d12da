"""A batch of scenes scores each scene with the bits it gets alone (scene_prep.SceneBatch)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from flowdrive_pipeline.metric_cache.cache import MetricCache
from flowdrive_pipeline.metric_cache.scene_prep import SceneBatch, ScenePrep
from flowdrive_pipeline.metric_cache.scorer import score_batch, score_states
from flowdrive_pipeline.metrics import epdms
from flowdrive_pipeline.metrics.epdms import score_scenes, score_trajectories
from flowdrive_pipeline.pdm.simulation import simulate_trajectories
from tests.worlds.straight_road import SceneSpec, Track, constant_velocity_poses

SUB_SCORES = ("nc", "dac", "ddc", "tlc", "progress", "ttc", "lk", "hc")


def _scenes(build: Callable[[SceneSpec], MetricCache]) -> list[MetricCache]:
    """Scenes that differ in every way the batch pads or concatenates: no track, a lead car, a
    cone and a rear car, a red light, an ego stopped on a track."""
    specs = [
        SceneSpec(speed=10.0, token="empty"),
        SceneSpec(speed=10.0, tracks=[Track("lead", "vehicle", 15.0, 0.0, speed=3.0)],
                  token="lead"),
        SceneSpec(x=20.0, speed=6.0, token="cone",
                  tracks=[Track("cone", "traffic_cone", 40.0, 0.0, length=0.5, width=0.5),
                          Track("rear", "vehicle", 5.0, 3.5, speed=9.0)]),
        SceneSpec(x=80.0, speed=10.0, red_connectors=(31,), token="red"),
        SceneSpec(speed=0.0, tracks=[Track("on", "vehicle", 1.0, 0.0)], token="overlap"),
    ]  # fmt: skip
    return [build(s) for s in specs]


def _proposals(cache: MetricCache) -> np.ndarray:
    """(3, 41, 11): straight, drifting left, braking."""
    speed = float(np.hypot(*cache.ego_state[3:5]))
    poses = np.stack([
        constant_velocity_poses(speed),
        constant_velocity_poses(speed, lateral=3.0),
        constant_velocity_poses(speed / 2.0),
    ])  # fmt: skip
    return simulate_trajectories(poses, cache.ego_state, cache.timestamp)


def test_batched_sub_scores_equal_each_scene_alone(build) -> None:
    caches = _scenes(build)
    preps = [ScenePrep.from_cache(c) for c in caches]
    states = [_proposals(c) for c in caches]
    rows = slice(1, 2)
    alone = [
        score_states(st, c, p, c.past_human_states, rows)
        for st, c, p in zip(states, caches, preps, strict=True)
    ]
    batched = score_batch(
        np.concatenate(states), SceneBatch.of(preps), [c.past_human_states for c in caches], rows
    )
    for name in SUB_SCORES:
        expected = np.concatenate([getattr(a, name) for a in alone])
        assert getattr(batched, name).tobytes() == expected.tobytes(), name
    assert batched.nc.min() < 1.0 and batched.tlc.min() == 0.0  # the scenes do score events


def test_batch_from_caches_equals_batch_of_preps(build) -> None:
    caches = _scenes(build)
    direct = SceneBatch.from_caches(caches)
    stacked = SceneBatch.of([ScenePrep.from_cache(c) for c in caches])
    for name in ("corners", "centers", "present", "radius", "inner_radius", "is_agent",
                 "stopped", "track_scene", "drivable_kinds", "lane_on_route"):  # fmt: skip
        assert np.array_equal(getattr(direct, name), getattr(stacked, name), equal_nan=True), name
    assert np.array_equal(direct.drivable.bounds, stacked.drivable.bounds, equal_nan=True)
    assert direct.centerlines == stacked.centerlines  # shared Polyline objects


def test_score_scenes_equals_each_scene_alone(build, monkeypatch) -> None:
    caches = _scenes(build)
    poses = [constant_velocity_poses(float(np.hypot(*c.ego_state[3:5])))[None] for c in caches]
    monkeypatch.setattr(epdms, "SCORE_BATCH_SCENES", 2)  # passes of 2, 2 and 1 scenes
    batched = score_scenes(caches, poses)
    for cache, pose, scores in zip(caches, poses, batched, strict=True):
        alone = score_trajectories(cache, ScenePrep.from_cache(cache), pose)
        assert scores.states.tobytes() == alone.states.tobytes()
        for name, value in alone.metrics.items():
            assert scores.metrics[name].tobytes() == value.tobytes(), (cache.token, name)
