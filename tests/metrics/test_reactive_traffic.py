"""navsim's reactive IDM traffic on the hand-built straight road (tests/worlds/straight_road.py)."""

from __future__ import annotations

import numpy as np

from flowdrive_pipeline.metrics import geometry_ops as G
from flowdrive_pipeline.metrics.epdms import scene_references
from flowdrive_pipeline.metrics.reactive_traffic import reactive_agent_boxes, reactive_cache
from flowdrive_pipeline.metrics.scorer import ScenePrep, collisions
from flowdrive_pipeline.metrics.simulation import initial_state_array, simulate_lqr_bicycle
from tests.worlds.straight_road import LANE_WIDTH, SceneSpec, Track, constant_velocity_poses

T = np.arange(1, 9) * 0.5


def _cut_in_poses(speed: float, shift: float) -> np.ndarray:
    """(8, 3) ego-frame poses: `shift` m to the right over 2 s (quintic), then straight."""
    tau = np.clip(T / 2.0, 0.0, 1.0)
    lateral = -shift * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
    return np.stack([speed * T, lateral, np.zeros_like(T)], 1)


def _ego_states(cache, poses: np.ndarray) -> np.ndarray:
    refs = scene_references(cache, poses[None])
    return simulate_lqr_bicycle(refs, initial_state_array(cache.ego_state))[1]  # (41, 11)


def _hits_track(states: np.ndarray, prep: ScenePrep, track: int) -> bool:
    _, _, n = collisions(G.ego_coords(states[None]), prep)
    return bool((n == track).any())


def test_reactive_traffic_yields_to_a_cut_in_that_log_replay_runs_into(build, road) -> None:
    # ego at 6 m/s, already half over the lane line, cuts in 17 m ahead of a car doing 12 m/s
    chaser = Track("chaser", "vehicle", -20.0, 0.0, speed=12.0)
    cache = build(SceneSpec(x=0.0, y=1.8, speed=6.0, tracks=[chaser]))
    states = _ego_states(cache, _cut_in_poses(6.0, 1.8))
    track = int(np.flatnonzero(cache.track_ids == "chaser")[0])
    assert _hits_track(states, ScenePrep.from_cache(cache), track)  # log replay: rear-ended
    reactive = reactive_cache(cache, road, states)
    assert not _hits_track(states, ScenePrep.from_cache(reactive), track)
    speeds = np.linalg.norm(np.diff(reactive.agent_boxes[:, track, :2], axis=0), axis=1) / 0.1
    assert speeds[-5:].mean() < 8.0  # it braked for the ego


def test_free_road_vehicle_keeps_to_its_lane_and_accelerates_towards_the_limit(build, road) -> None:
    car = Track("car", "vehicle", 30.0, 0.0, speed=8.0)
    cache = build(SceneSpec(x=0.0, y=LANE_WIDTH, speed=8.0, tracks=[car]))
    boxes = reactive_agent_boxes(cache, road, _ego_states(cache, constant_velocity_poses(8.0)))
    track = int(np.flatnonzero(cache.track_ids == "car")[0])
    np.testing.assert_allclose(boxes[:, track, 1], 0.0, atol=1e-6)  # on lane 11's baseline
    travelled = boxes[-1, track, 0] - boxes[0, track, 0]
    # IDM from 8 m/s with a_max 1 m/s^2 towards the 15 m/s limit: 32 m < x < 8 * 4 + 0.5 * 4^2
    assert 32.0 < travelled < 40.0


def test_pedestrians_and_static_objects_are_replayed_from_the_log(build, road) -> None:
    walker = Track("walker", "pedestrian", 20.0, -4.0, heading=np.pi / 2, speed=1.0)
    cone = Track("cone", "traffic_cone", 40.0, 0.0, length=0.5, width=0.5)
    cache = build(SceneSpec(speed=5.0, tracks=[walker, cone]))
    boxes = reactive_agent_boxes(cache, road, _ego_states(cache, constant_velocity_poses(5.0)))
    np.testing.assert_array_equal(boxes, cache.agent_boxes)
