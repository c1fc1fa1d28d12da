"""navsim's reactive IDM traffic on the hand-built straight road (tests/worlds/straight_road.py)."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from flowdrive_pipeline.metric_cache.scene_prep import SceneBatch, ScenePrep
from flowdrive_pipeline.metric_cache.scorer import collisions
from flowdrive_pipeline.metrics.epdms import epdms, scene_references, score_trajectories
from flowdrive_pipeline.metrics.reactive_traffic import (
    GeometryMemo,
    IDMAgent,
    Occupant,
    Rail,
    ReactiveParams,
    _leader,
    apart,
    box_corners,
    box_polygon,
    build_agents,
    ego_center,
    ego_occupants,
    ego_polygon,
    map_rails,
    reactive_agent_boxes,
    reactive_cache,
    starting_rail,
)
from flowdrive_pipeline.metrics.two_stage import reactive_metrics
from flowdrive_pipeline.pdm import geometry_ops as G
from flowdrive_pipeline.pdm.simulation import initial_state_array, simulate_lqr_bicycle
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
    _, _, n = collisions(G.ego_coords(states[None]), SceneBatch.of([prep]))
    return bool((n == track).any())


def test_reactive_traffic_yields_to_a_cut_in_that_log_replay_runs_into(build, road) -> None:
    # ego at 6 m/s, already half over the lane line, cuts in 17 m ahead of a car doing 12 m/s
    chaser = Track("chaser", "vehicle", -20.0, 0.0, speed=12.0)
    cache = build(SceneSpec(x=0.0, y=1.8, speed=6.0, tracks=[chaser]))
    states = _ego_states(cache, _cut_in_poses(6.0, 1.8))
    track = int(np.flatnonzero(cache.track_ids == "chaser")[0])
    assert _hits_track(states, ScenePrep.from_cache(cache), track)  # log replay: rear-ended
    reactive = reactive_cache(cache, road, states)
    assert not _hits_track(states, ScenePrep.from_cache(reactive, log_replay=False), track)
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


# --------------------------------------------------------------------------- rails and leaders
CURVE = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 2.0], [28.0, 8.0], [32.0, 16.0]])


def test_rail_pose_matches_linear_interpolation_on_a_curved_path() -> None:
    rail = Rail.of(CURVE, None)
    for s in (-3.0, 0.0, 4.0, 10.0, 15.1, 29.5, rail.length, rail.length + 2.0):
        c = float(np.clip(s, 0.0, rail.length))
        k = int(np.clip(np.searchsorted(rail.stations, c, side="right") - 1, 0, len(CURVE) - 2))
        seg = CURVE[k + 1] - CURVE[k]
        xy = CURVE[k] + (c - rail.stations[k]) / (rail.stations[k + 1] - rail.stations[k]) * seg
        np.testing.assert_array_equal(rail.pose_at(s), [*xy, np.arctan2(seg[1], seg[0])])


def test_rail_centreline_keeps_the_vertices_strictly_between_its_ends() -> None:
    rail = Rail.of(CURVE, None)
    start, end = 5.0, float(rail.stations[3])  # the end on a vertex: that vertex once
    coords = shapely.get_coordinates(rail.centreline(start, end))
    expected = [rail.pose_at(start)[:2], CURVE[1], CURVE[2], CURVE[3]]
    np.testing.assert_array_equal(coords, expected)
    stub = shapely.get_coordinates(rail.centreline(12.0, 12.0))  # a 1 mm stub, not a point
    np.testing.assert_allclose(stub[1] - stub[0], [1e-3, 0.0])


def _agent_on_x_axis(progress: float) -> IDMAgent:
    rail = Rail.of(np.array([[0.0, 0.0], [200.0, 0.0]]), None)
    return IDMAgent(0, rail, progress, 8.0, 4.8, 2.0, 10.0)


@pytest.mark.parametrize(("edge", "leads"), [(0.99, True), (1.01, False)])
def test_a_car_grazing_the_path_corridor_is_the_leader(edge: float, leads: bool) -> None:
    # the agent's corridor reaches y = +-1 (half its width); the car's near side is at `edge`
    agent = _agent_on_x_axis(10.0)
    car = shapely.box(40.0, edge, 44.5, edge + 2.0)
    ego = np.zeros(11)
    ego[:2] = (-150.0, 0.0)  # far behind, off the agent's path
    own = Occupant.of(agent.box())
    occupancy = {0: own, 1: Occupant.of(car), "ego": Occupant.of(ego_polygon(ego))}
    lead = IDMAgent(1, agent.rail, 42.0, 3.0, 4.5, 2.0, 10.0)
    gap, speed, rear = _leader(agent, own, occupancy, ego, {1: lead}, ReactiveParams())
    if leads:
        assert gap == pytest.approx(40.0 - (10.0 + 2.4)) and speed == pytest.approx(3.0)
    else:  # free road: the end of the path
        assert (gap, speed, rear) == (pytest.approx(190.0), 0.0, pytest.approx(2.4))


def test_an_idm_agent_path_ends_one_baseline_vertex_short_as_nuplans(build, road) -> None:
    """nuPlan idm/utils.py::create_path_from_se2 zips the baseline's states with the P - 1
    entries of `np.diff(progress)`, so an IDM agent's path (and its free-road gap) ends at the
    last-but-one vertex: on navsim's run of a generated world, a car 9.371 m before its lane's
    end had 8.871 m to go (0.5 m vertex spacing)."""
    car = Track("car", "vehicle", 30.0, 0.0, speed=8.0)
    cache = build(SceneSpec(x=0.0, y=LANE_WIDTH, speed=8.0, tracks=[car]))
    rails = map_rails(road)
    (agent,), _ = build_agents(cache, rails, initial_state_array(cache.ego_state), ReactiveParams())
    baseline, _, _ = starting_rail(rails, cache.agent_boxes[0, agent.track, :3])
    np.testing.assert_array_equal(agent.rail.points, baseline.points[:-1])
    assert agent.rail.length == pytest.approx(baseline.length - 0.5)
    own = Occupant.of(agent.box())
    gap, _, _ = _leader(agent, own, {agent.track: own}, np.zeros(11), {}, ReactiveParams())
    assert gap == pytest.approx(baseline.length - 0.5 - agent.progress)


# --------------------------------------------------------------------------- t = 0 overlaps
# A stage-2 start 1 m aside puts the ego's front right corner onto a car parked off the lane:
# ego rear axle (0, 0), box x in [-1.127, 4.049], y in [-1.1485, 1.1485]; the car's box x in
# [3.75, 8.25], y in [-3.1, -1.1]: 0.30 m x 0.0485 m overlap at t = 0.
PARKED = Track("parked", "vehicle", 6.0, -2.1)


def test_reactive_scoring_counts_a_car_the_ego_starts_overlapping_as_navsim(build, road) -> None:
    """navsim v2.2, reactive policy, scored as pdm_score.py::pdm_score_from_interpolated_trajectory:
    - step 0 is metric_cache.current_tracked_objects unfiltered
      (abstract_traffic_agents_policy.py::AbstractTrafficAgentsPolicy.simulate_environment,
      `return metric_cache.current_tracked_objects + future_detections_tracks`), and the car,
      centred off the lanes and stopped, is held at its t = 0 box as an open-loop parked vehicle
      (navsim_idm_agents.py::get_observation, case 1);
    - the scorer's observation is rebuilt from those tracks with `_collided_track_ids = []`
      (pdm_observation.py::update_detections_tracks), so nothing is ignored;
    - NC: at step 0 the ego (5 m/s > 0.05) meets a stopped track: STOPPED_TRACK_COLLISION
      (pdm_scorer_utils.py::get_collision_type), at fault, a VEHICLE: 0.0
      (pdm_scorer.py::_calculate_no_at_fault_collision);
    - PDM-Closed starts from the same state, so it collides too: both multipliers are 0, the
      masked progress maximum 0 <= 5 m and EP is 1 (pdm_scorer.py::_aggregate_pdm_scores);
    - TTC: at step 0, offset 0 the car's centre (6, -2.1) lies 19.3 deg off the ego's heading,
      `is_agent_ahead` (< 30 deg): 0.0 (pdm_scorer.py::_calculate_ttc);
    - DAC, DDC, TLC, LK, HC: the ego drives straight along lane 11 at constant speed: 1.
    """
    cache = build(SceneSpec(speed=5.0, tracks=[PARKED]))
    metrics, _ = reactive_metrics(cache, road, constant_velocity_poses(5.0), human_filter=False)
    expected = {"nc": 0.0, "dac": 1.0, "ddc": 1.0, "tlc": 1.0, "ep": 1.0, "ttc": 0.0, "lk": 1.0,
                "hc": 1.0}  # fmt: skip
    assert metrics == expected
    assert epdms({k: np.array([v]) for k, v in {**metrics, "ec": 1.0}.items()})[0] == 0.0


def test_log_replay_scoring_removes_a_car_the_ego_starts_overlapping(build) -> None:
    """navsim's non-reactive policy drops the car from every frame
    (log_replay_traffic_agents.py::LogReplayTrafficAgents.simulate_environment,
    `colliding_agents`): no collision, no TTC infraction, and EP against PDM-Closed's progress
    (which ignores the car as well: pdm_observation.py::update, `_collided_track_ids`)."""
    cache = build(SceneSpec(speed=5.0, tracks=[PARKED]))
    prep = ScenePrep.from_cache(cache)
    track = int(np.flatnonzero(cache.track_ids == "parked")[0])
    assert not prep.present[:, track].any()
    assert ScenePrep.from_cache(cache, log_replay=False).present[:, track].all()
    metrics = score_trajectories(cache, prep, constant_velocity_poses(5.0)[None], False).metrics
    assert metrics["nc"][0] == 1.0 and metrics["ttc"][0] == 1.0
    assert 0.0 < metrics["ep"][0] < 1.0  # PDM-Closed accelerates towards 15 m/s, the agent not


# --------------------------------------------------------------------------- exact shortcuts
# The module skips and reuses work (Python-float boxes, bounding-box prefilters, lazily built
# footprints, a geometry memo); each shortcut must give what the plain computation gives, bit
# for bit, or exclude only what the exact test excludes.
WINDING = CURVE + np.array([300.0, 200.0])  # away from the origin, so rounding shows


def _plain_footprint(agent: IDMAgent, headway: float) -> shapely.Geometry:
    """idm_agent.py::projected_footprint the plain way: numpy corners, shapely.Polygon."""
    ahead = agent.progress + agent.length / 2 + agent.velocity * headway
    path = agent.rail.corridor(agent.progress - agent.length / 2, ahead, agent.width / 2)
    x, y, heading = agent.rail.pose_tuple(agent.progress)
    corners = G.agent_corners(np.array([[x, y, heading, agent.length, agent.width]]))[0]
    return shapely.union(path, shapely.Polygon(corners))


def test_box_corners_are_agent_corners_bit_for_bit() -> None:
    rng = np.random.default_rng(0)
    rail = Rail.of(WINDING, None)
    for s in rng.uniform(-1.0, rail.length + 1.0, 200):
        length, width = rng.uniform(0.5, 12.0), rng.uniform(0.5, 3.0)
        x, y, heading = rail.pose_tuple(s)
        expected = G.agent_corners(np.array([[x, y, heading, length, width]]))[0]  # (4, 2)
        np.testing.assert_array_equal(box_corners(rail.pose_trig(s), length, width), expected)
        assert shapely.to_wkb(box_polygon(expected.tolist())) == shapely.to_wkb(
            shapely.Polygon(expected)
        )


def test_centreline_bounds_hold_the_centreline() -> None:
    rng = np.random.default_rng(1)
    rail = Rail.of(WINDING, None)
    ends = rng.uniform(-2.0, rail.length + 2.0, (300, 2))
    ends[:20, 1] = ends[:20, 0]  # the 1 mm stub
    ends[20:40, 1] = rail.length  # the path ahead, to the end
    for start, end in np.sort(ends, axis=1):
        x0, y0, x1, y1 = shapely.bounds(rail.centreline(start, end))
        b0, c0, b1, c1 = rail.centreline_bounds(start, end)
        assert b0 <= x0 and c0 <= y0 and x1 <= b1 and y1 <= c1


@pytest.mark.parametrize(("gap", "reach", "expected"), [(1.0, 0.99, True), (1.0, 0.9995, False)])
def test_apart_keeps_a_slack_on_top_of_the_reach(gap: float, reach: float, expected: bool) -> None:
    a, b = (0.0, 0.0, 2.0, 1.0), (2.0 + gap, 0.5, 4.0 + gap, 3.0)  # gap along x only
    assert apart(a, b, reach) is expected and apart(b, a, reach) is expected


def test_projected_footprint_is_the_plain_one_and_within_its_bounds() -> None:
    rng = np.random.default_rng(2)
    rail = Rail.of(WINDING, None)
    memo = GeometryMemo()
    velocities = [0.0, *rng.uniform(0.0, 15.0, 49)]
    for progress, velocity in zip(rng.uniform(0.0, rail.length, 50), velocities, strict=True):
        agent = IDMAgent(0, rail, float(progress), float(velocity), 4.6, 1.9, 10.0, memo)
        occupant = agent.projected_footprint(1.5)
        footprint = occupant.geometry()
        assert shapely.to_wkb(footprint) == shapely.to_wkb(_plain_footprint(agent, 1.5))
        x0, y0, x1, y1 = shapely.bounds(footprint)
        b0, c0, b1, c1 = occupant.bounds
        assert b0 <= x0 and c0 <= y0 and x1 <= b1 and y1 <= c1
        # the same state again: the memo's geometry, not a new one
        assert agent.projected_footprint(1.5).geometry() is footprint


def test_geometry_memo_builds_once_and_forgets_the_least_recently_used() -> None:
    memo, built = GeometryMemo(shapes=2), []

    def build(name: str):  # noqa: ANN202
        return lambda: built.append(name) or shapely.Point(len(built), 0.0)

    a = memo.shape("a", build("a"))
    memo.shape("b", build("b"))
    assert memo.shape("a", build("a")) is a  # a is now the most recent
    memo.shape("c", build("c"))  # evicts b
    memo.shape("a", build("a"))
    memo.shape("b", build("b"))
    assert built == ["a", "b", "c", "b"]


def test_geometry_memo_computes_only_the_unknown_relations_in_one_call() -> None:
    memo, calls = GeometryMemo(), []
    lines = {f"l{y}": shapely.LineString([(0, y), (1, y)]) for y in (0, 1, 3)}
    point = shapely.Point(0.5, 0.0)

    def relate(keys: list) -> list:
        def distances(todo: list[int]) -> np.ndarray:  # todo: positions in keys
            calls.append([keys[i] for i in todo])
            return shapely.distance(np.array([lines[keys[i] or "l0"] for i in todo]), point)

        return memo.relations(keys, distances)

    assert relate(["l0", "l1"]) == [0.0, 1.0]
    # l1 known, l3 new; None is not memoisable (computed, here as l0)
    assert relate(["l1", "l3", None]) == [1.0, 3.0, 0.0]
    assert relate([None, "l3"]) == [0.0, 3.0]
    assert calls == [["l0", "l1"], ["l3", None], [None]]


def _plain_leader(agent: IDMAgent, own: shapely.Geometry, geoms: dict) -> tuple[float, object]:
    """The leader search without prefilters: every shape against the buffered path ahead."""
    corridor = agent.rail.centreline(agent.progress, agent.rail.length).buffer(
        agent.width / 2, cap_style="flat"
    )
    hits = [k for k, g in geoms.items() if g.intersects(corridor)]
    if not hits:
        return agent.rail.length - agent.progress, None
    distances = [own.distance(geoms[k]) for k in hits]
    return min(distances), hits[int(np.argmin(distances))]


def test_leader_search_equals_the_search_without_prefilters() -> None:
    rng = np.random.default_rng(3)
    rail = Rail.of(WINDING, None)
    leaders = set()
    for _ in range(40):
        agent = IDMAgent(0, rail, float(rng.uniform(0, 10)), 5.0, 4.6, 1.9, 10.0)
        others = {}
        for k in range(1, rng.integers(1, 6)):  # 0-4 cars up to 6 m off the rail, some overlapping
            other = IDMAgent(k, rail, float(rng.uniform(0, rail.length)), 3.0, 4.6, 1.9, 10.0)
            others[k] = (other, other.projected_footprint(1.5), rng.uniform(-6.0, 6.0, 2))
        occupancy: dict[object, Occupant] = {0: agent.projected_footprint(1.5)}
        plain: dict[object, shapely.Geometry] = {}
        for k, (_, footprint, shift) in others.items():
            moved = shapely.transform(footprint.geometry(), lambda xy, d=shift: xy + d)
            occupancy[k], plain[k] = Occupant.of(moved), moved
        by_track = {k: other for k, (other, _, _) in others.items()}
        own = occupancy[0]
        gap, _, _ = _leader(agent, own, occupancy, np.zeros(11), by_track, ReactiveParams())
        expected_gap, leader = _plain_leader(agent, own.geometry(), plain)
        assert gap == expected_gap
        leaders.add(leader is None)
    assert leaders == {True, False}  # both free roads and leaders were met


def test_batched_ego_occupants_are_the_per_state_ones() -> None:
    rng = np.random.default_rng(4)
    states = np.zeros((41, 11))
    states[:, :3] = rng.uniform([-500, -500, -np.pi], [500, 500, np.pi], (41, 3))
    occupants, centers = ego_occupants(states)
    for state, occupant, center in zip(states, occupants, centers, strict=True):
        assert shapely.to_wkb(occupant.geometry()) == shapely.to_wkb(ego_polygon(state))
        assert center == tuple(ego_center(state))
        assert occupant.bounds == tuple(shapely.bounds(ego_polygon(state)))
