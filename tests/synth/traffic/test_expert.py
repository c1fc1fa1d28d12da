"""Expert quality on >= 500 scenes of a metric-only world with every interactive scenario
(synth/traffic/scenarios/), checked on the GPKG read back: no collision with any agent box, inside
the drivable area, never in a red on-route connector, comfortable; and its overtaking decisions
on a hand-built road."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from flowdrive_pipeline.geometry import box_corners, ego_corners, local_to_global
from flowdrive_pipeline.navsim import map_api as m
from flowdrive_pipeline.navsim.gpkg import map_gpkg_path, read_gpkg
from flowdrive_pipeline.navsim.scene import Scene
from flowdrive_pipeline.navsim.splits import load_scenes
from flowdrive_pipeline.synth.stage import SynthConfig, run_synth
from flowdrive_pipeline.synth.traffic.fleet import occupancy
from flowdrive_pipeline.workspace import Workspace
from tests.synth.traffic.fleets import INNER, NETWORK, OUTER, make_fleet

# 12 logs x 56 frames: 43 scenes per log, 516 in all; its own seed, no sensors (fast). Such a
# world sees 0-4 oncoming cars for an unprotected left and 3-7 completed cut-ins; of seeds 0-10
# of generator 9, seeds 6-9 tag every kind (seed 8: 11 unprotected-left, 9 occluded scenes).
EXPERT_WORLD = SynthConfig(
    logs=12, seed=8, frames_per_log=56, test_fraction=0.25, cameras="", lidar=False, workers=2
)

# navsim_v2_metrics.md §1.3.8 history-comfort bounds
LON_ACCEL = (-4.05, 2.40)
LAT_ACCEL = 4.89
YAW_RATE = 0.95


@pytest.fixture(scope="module")
def expert_world(tmp_path_factory: pytest.TempPathFactory) -> Workspace:
    workspace = Workspace.at(tmp_path_factory.mktemp("expert_world") / "data")
    run_synth(EXPERT_WORLD, workspace)
    return workspace


@pytest.fixture(scope="module")
def scenes(expert_world: Workspace) -> list[Scene]:
    out = load_scenes(expert_world, "navtrain", progress=False)
    out += load_scenes(expert_world, "navtest", progress=False)
    assert len(out) >= 500
    return out


class _MapView:
    def __init__(self, workspace: Workspace, location: str) -> None:
        api = read_gpkg(map_gpkg_path(workspace.raw_maps, location))
        parts = [api.layer(n).geometry for n in (m.LANE_GROUPS, m.INTERSECTIONS, m.CARPARK_AREAS)]
        self.drivable = shapely.union_all(np.concatenate(parts))
        shapely.prepare(self.drivable)
        polys = api.layer(m.LANE_CONNECTOR_POLYGONS)
        self.connector_polygon = dict(
            zip(polys.column("lane_connector_fid").tolist(), polys.geometry, strict=True)
        )
        conns = api.layer(m.LANE_CONNECTORS)
        self.connector_group = dict(
            zip(conns.fid.tolist(), conns.column("lane_group_connector_fid").tolist(), strict=True)
        )


def test_expert_never_collides_leaves_the_road_or_runs_a_red(
    expert_world: Workspace, scenes: list[Scene]
) -> None:
    # every frame a scene scores (current + future), each checked once: scenes overlap
    frames = {f.token: f for s in scenes for f in s.frames[s.num_history - 1 :]}
    assert len(frames) >= 500
    views = {loc: _MapView(expert_world, loc) for loc in {s.map_name for s in scenes}}
    by_map: dict[str, list] = {}
    for frame in frames.values():
        by_map.setdefault(frame.map_name, []).append(frame)
    for location, group in by_map.items():
        view = views[location]
        poses = np.stack([f.ego.pose for f in group])  # (F, 3)
        egos = shapely.polygons(ego_corners(poses))  # (F,)
        inside = view.drivable.contains(egos)
        assert inside.all(), f"off the drivable area in {group[int(np.argmin(inside))].token}"
        for frame, ego in zip(group, egos, strict=True):
            boxes = frame.annotations.boxes
            if len(boxes):
                glob = local_to_global(boxes[:, [0, 1, 6]], frame.ego.pose)
                agents = shapely.polygons(box_corners(glob, boxes[:, 3], boxes[:, 4]))
                assert not shapely.intersects(agents, ego).any(), f"collision in {frame.token}"
            route = set(frame.roadblock_ids)
            red = [
                c
                for c, is_red in frame.traffic_lights
                if is_red and view.connector_group[c] in route
            ]
            polygons = np.array([view.connector_polygon[c] for c in red], dtype=object)
            assert not shapely.intersects(polygons, ego).any(), f"red light run at {frame.token}"


def test_pedestrians_never_walk_into_a_vehicle(scenes: list[Scene]) -> None:
    """No pedestrian box overlaps a vehicle box in any frame: a jaywalker stepping out behind a
    passing car must find it gone (builder 14's first try let cars that braked for it stop on
    the crossing, into its way)."""
    frames = {f.token: f for s in scenes for f in s.frames}
    for frame in frames.values():
        hits = frame.annotations.overlapping("pedestrian", "vehicle")
        assert not len(hits), f"a pedestrian inside a vehicle in {frame.token}"


def test_expert_motion_is_comfortable(scenes: list[Scene]) -> None:
    for scene in scenes:
        poses = np.stack([f.ego.pose for f in scene.frames])  # (T, 3) 2 Hz
        accel = np.stack([f.ego.acceleration for f in scene.frames])  # (T, 2) ego frame
        assert np.all((accel[:, 0] > LON_ACCEL[0]) & (accel[:, 0] < LON_ACCEL[1]))
        assert np.all(np.abs(accel[:, 1]) < LAT_ACCEL)
        yaw_rate = np.diff(np.unwrap(poses[:, 2])) / 0.5
        assert np.all(np.abs(yaw_rate) < YAW_RATE)
        speed = np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1) / 0.5
        assert speed.max() < 15.0  # never faster than the 13.4 m/s limit by much


def test_world_has_motion_turns_and_commands(scenes: list[Scene]) -> None:
    speeds = np.array([s.current.ego.velocity[0] for s in scenes])
    assert np.mean(speeds > 1.0) > 0.3  # the ego drives in a good share of scenes
    commands = np.stack([s.current.ego.driving_command for s in scenes]).sum(0)
    assert commands[1] > 0 and commands[0] + commands[2] > 0 and commands[3] == 0


def test_route_starts_where_the_ego_is_and_reaches_beyond_the_log(
    expert_world: Workspace, scenes: list[Scene]
) -> None:
    for location in {s.map_name for s in scenes}:
        api = read_gpkg(map_gpkg_path(expert_world.raw_maps, location))
        blocks = {}
        for name in (m.LANE_GROUPS, m.LANE_GROUP_CONNECTORS):
            layer = api.layer(name)
            blocks.update(zip(layer.fid.tolist(), layer.geometry, strict=True))
        for scene in (s for s in scenes if s.map_name == location):
            frame = scene.current
            assert len(frame.roadblock_ids) >= 3  # roadblock, connector, roadblock at least
            first = blocks[frame.roadblock_ids[0]].buffer(0.5)
            assert first.contains(shapely.Point(frame.ego.pose[:2])), frame.token


def test_every_scenario_is_set_up_and_tagged(expert_world: Workspace) -> None:
    """The generator makes each scenario happen, and the tags (from the logs) see them."""
    import json

    from flowdrive_pipeline.navsim.scenarios import read_scenario_tags

    extra = json.loads((expert_world.raw / "manifest.json").read_text())["extra"]
    events = extra["scenario_events"]
    for event in (
        "cut_in:done",
        "lead_brake:done",
        "jaywalker:steps_out",
        "blocked_lane:placed",
        "carpark_exit:pulls_out",
    ):
        assert events.get(event, 0) > 0, event
    tags = read_scenario_tags(expert_world)
    seen = {t for scene_tags in tags.values() for t in scene_tags}
    assert {"cut_in", "lead_brake", "jaywalker", "blocked_lane", "carpark_exit"} <= seen
    assert {"occluded_pedestrian", "unprotected_left"} <= seen
    assert {"turn", "lane_change", "cruise", "stop"} <= seen


def _lone_ego(onset: float):
    """A one-vehicle fleet (the ego) whose stops take `onset` m/s^2."""
    from tests.synth.traffic.fleets import make_fleet

    ego = make_fleet([0], [0.0], [0.0])
    ego.stop_onset[0] = onset
    return ego


def _follow_to_a_stop(v_init: float, extra_gap: float) -> np.ndarray:
    """1-D: a traffic car brakes (IDM) for a stop line 150 m ahead, the expert follows it (IDM,
    then its late stop behind the standing car, jerk-limited, as in the world). (T, 4) leader
    front position and speed, ego rear axle position and speed at 10 Hz."""
    from flowdrive_pipeline.synth.traffic import expert as ex
    from flowdrive_pipeline.synth.traffic.fleet import FAR
    from flowdrive_pipeline.synth.traffic.following import (
        TRAFFIC_DRIVER,
        following_acceleration,
        idm_acceleration,
    )

    dt, half_length = 0.1, 2.4
    xl, vl, xe, ve = 30.0 + extra_gap, v_init, 0.0, v_init
    expert, ego = ex.Expert(np.random.default_rng(0)), _lone_ego(ex.STOP_ONSET[0])
    rows = []
    for _ in range(400):
        al = max(idm_acceleration(vl, 13.4, 150.0 - xl, vl, TRAFFIC_DRIVER), -4.0)
        gap = xl - half_length - xe - ex.EGO_FRONT
        ego.v[0] = ve
        a = following_acceleration(ego, 0, 13.4, gap, vl, FAR, ex.EGO_DRIVER)
        a = ex.smooth_acceleration(expert, max(a, -ex.EGO_DRIVER.b_max), dt)
        rows.append((xl, vl, xe, ve))
        vl = max(vl + al * dt, 0.0)
        xl += vl * dt
        ve = max(ve + a * dt, 0.0)
        xe += ve * dt
        if ve == 0.0:
            expert.a_prev = max(expert.a_prev, 0.0)
    return np.array(rows)


def _cv_forecast_plan_hits(track: np.ndarray, k: int) -> bool:
    """A planner like navsim's PDM-Closed IDM (accel 1.5, decel 3, headway 1.5 s, 1 m gap),
    forecasting the leader at constant velocity from frame k for 4 s: does it hit the leader
    that really drives on?"""
    from flowdrive_pipeline.synth.traffic.expert import EGO_FRONT
    from flowdrive_pipeline.synth.traffic.following import (
        DriverParams,
        idm_acceleration,
    )

    pdm = DriverParams(a_max=1.5, b_comf=3.0, b_max=3.0, headway=1.5, min_gap=1.0)
    xl0, vl0, x, v = track[k]
    for j in range(1, 41):
        gap = xl0 + vl0 * j * 0.1 - 2.4 - x - EGO_FRONT
        a = max(idm_acceleration(v, 13.4, gap, v - vl0, pdm), -pdm.b_max)
        v = max(v + a * 0.1, 0.0)
        x += v * 0.1
        if track[k + j, 0] - 2.4 - x - EGO_FRONT < 0.0:
            return True
    return False


def test_expert_following_a_car_to_a_stop_keeps_room_for_a_forecast_error() -> None:
    """Behind a car stopping at a light the expert slows early and keeps its 2 s, so a planner
    that forecasts the car at constant velocity (as navsim's PDM-Closed does) rarely runs into
    it from the logged state: 10 % of the frames (with 1.5 s, 2.5 m, 2 m/s^2: 22 %)."""
    frames = hits = 0
    for v_init in (6.0, 8.0, 10.0, 12.0):
        for extra_gap in (0.0, 10.0, 20.0):
            track = _follow_to_a_stop(v_init, extra_gap)
            for k in range(0, len(track) - 41, 5):
                if track[k, 3] > 0.5:
                    frames += 1
                    hits += _cv_forecast_plan_hits(track, k)
    assert frames > 300
    assert hits / frames < 0.12


def _approach_a_stop(v_init: float, onset: float, ahead: float = 90.0) -> np.ndarray:
    """1-D: the expert at v_init m/s (its desired speed) meets a fixed point (a red stop line)
    `ahead` m beyond its front bumper. (T, 3) gap to the point, speed, acceleration at 10 Hz."""
    from flowdrive_pipeline.synth.traffic import expert as ex
    from flowdrive_pipeline.synth.traffic.fleet import FAR
    from flowdrive_pipeline.synth.traffic.following import (
        following_acceleration,
    )

    expert, ego = ex.Expert(np.random.default_rng(0)), _lone_ego(onset)
    x, v, rows = 0.0, v_init, []
    for _ in range(300):
        ego.v[0] = v
        wanted = following_acceleration(ego, 0, v_init, FAR, v_init, ahead - x, ex.EGO_DRIVER)
        a = ex.smooth_acceleration(expert, max(wanted, -ex.EGO_DRIVER.b_max), 0.1)
        a = max(a, -v / 0.1)
        rows.append((ahead - x, v, a))
        v = max(v + a * 0.1, 0.0)
        x += v * 0.1
        if v == 0.0:
            expert.a_prev = max(expert.a_prev, 0.0)
    return np.array(rows)


@pytest.mark.parametrize("v_init", [6.0, 9.0, 12.0, 14.0])
def test_expert_stops_for_a_fixed_point_late_and_firmly(v_init: float) -> None:
    """Nothing in the ego status gives a stop away until a constant deceleration of the onset
    would be needed; then it stops just short of the point, never past it, within the
    comfort bounds."""
    from flowdrive_pipeline.synth.traffic import expert as ex
    from flowdrive_pipeline.synth.traffic.following import (
        STOP_MARGIN,
    )

    for onset in ex.STOP_ONSET:
        track = _approach_a_stop(v_init, onset)
        gap, speed, accel = track.T
        first_brake = int(np.argmax(accel < -0.05))
        # braking starts within ~1.3 x the constant-deceleration stopping distance (plus the
        # distance covered while the deceleration builds up), not IDM's 60-80 m out
        build_up = v_init * onset / ex.JERK_DOWN
        assert gap[first_brake] < 1.3 * v_init**2 / (2 * onset) + build_up
        assert gap.min() >= 0.0
        assert speed[-1] == 0.0 and gap[-1] < STOP_MARGIN + 1.0
        assert accel.min() >= -ex.EGO_DRIVER.b_max - 1e-9
        assert accel.min() <= -0.8 * onset  # firm, not a creep


def test_the_ego_asks_to_overtake_a_slow_leader_once_per_lane() -> None:
    from flowdrive_pipeline.synth.traffic import expert as ex

    fleet = make_fleet([INNER.fid, INNER.fid], [40.0, 65.0], [12.0, 4.0])
    occupied = occupancy(fleet, NETWORK)
    expert = ex.Expert(np.random.default_rng(0))
    ex.consider_overtaking(expert, fleet, NETWORK, occupied, (20.0, 4.0), 13.4)
    assert expert.lane_change_to == OUTER.fid
    assert expert.target_connector in NETWORK.segments[OUTER.fid].successors
    expert.lane_change_to = -1  # given up (say, no gap): it does not ask again on this lane
    ex.consider_overtaking(expert, fleet, NETWORK, occupied, (20.0, 4.0), 13.4)
    assert expert.lane_change_to == -1
    for gap, lead_v in ((20.0, 11.0), (60.0, 4.0), (20.0, 0.5)):  # fast, far, standing
        fresh = ex.Expert(np.random.default_rng(0))
        ex.consider_overtaking(fresh, fleet, NETWORK, occupied, (gap, lead_v), 13.4)
        assert fresh.lane_change_to == -1


@pytest.mark.parametrize("other_ahead, blocked, overtakes", [
    (None, False, True),  # the other lane is free
    (90.0, False, True),  # free 25 m beyond the leader: 46 m ahead >= 21 + 20
    (75.0, False, False),  # 31 m ahead: not 20 m freer (the zigzag between slow cars)
    (None, True, False),  # blocked further on: it would strand the ego behind the blockage
])  # fmt: skip
def test_the_ego_overtakes_only_into_a_freer_unblocked_lane(
    other_ahead: float | None, blocked: bool, overtakes: bool
) -> None:
    from flowdrive_pipeline.synth.traffic import expert as ex

    lanes, s, v = [INNER.fid, INNER.fid], [40.0, 65.0], [12.0, 4.0]
    if other_ahead is not None:
        lanes, s, v = [*lanes, OUTER.fid], [*s, other_ahead], [*v, 4.0]
    fleet = make_fleet(lanes, s, v)
    occupied = occupancy(fleet, NETWORK)
    expert = ex.Expert(np.random.default_rng(0))
    gap = 65.0 - fleet.rear[1] - (40.0 + fleet.front[0])
    avoid = frozenset({OUTER.fid}) if blocked else frozenset()
    ex.consider_overtaking(expert, fleet, NETWORK, occupied, (gap, 4.0), 13.4, avoid)
    assert (expert.lane_change_to == OUTER.fid) == overtakes
