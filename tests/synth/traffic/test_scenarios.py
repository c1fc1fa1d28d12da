"""Scenario mechanics with known answers: lateral manoeuvres, lane occupancy and gaps, cone
zones, stopping distances, and the rates' validation."""

from __future__ import annotations

import numpy as np
import pytest

from flowdrive_pipeline.errors import ConfigError
from flowdrive_pipeline.synth.map.roads import LANE_WIDTH
from flowdrive_pipeline.synth.map.town import build_network
from flowdrive_pipeline.synth.traffic.fleet import (
    DT,
    FAR,
    Fleet,
    SegmentTable,
    lateral_offsets,
    occupancy,
    path_chain,
    start_lane_change,
    station_on,
    update_lateral,
)
from flowdrive_pipeline.synth.traffic.following import (
    lane_change_gaps,
    lane_change_safe,
    leader_gaps,
    pedestrian_gap,
)
from flowdrive_pipeline.synth.traffic.scenarios.jaywalkers import _accelerated
from flowdrive_pipeline.synth.traffic.scenarios.state import ScenarioRates, ego_stop_distance
from flowdrive_pipeline.synth.traffic.snapshot import cone_zone_boxes
from flowdrive_pipeline.synth.traffic.world import fleet_poses
from tests.synth.traffic.fleets import make_fleet

NETWORK = build_network("sg-one-north")
INNER = next(s for s in NETWORK.lanes if s.right is not None and s.line.length > 150.0)
OUTER = NETWORK.segments[INNER.right]




def test_lane_change_keeps_the_pose_and_ends_on_the_new_lane() -> None:
    fleet = make_fleet([INNER.fid], [40.0], [10.0])
    table = SegmentTable(NETWORK)
    before = fleet_poses(fleet, table)[0]
    start_lane_change(fleet, 0, OUTER.fid, NETWORK, 30.0)
    after = fleet_poses(fleet, table)[0]
    assert fleet.seg[0] == OUTER.fid and fleet.lat0[0] == pytest.approx(LANE_WIDTH)
    assert np.allclose(before[:2], after[:2], atol=0.05)  # no jump sideways
    for _ in range(40):  # 40 m at 10 m/s > 30 m
        fleet.s = fleet.s + fleet.v * DT
        update_lateral(fleet)
    assert fleet.lat0[0] == 0.0 and fleet.old_lane[0] == -1
    d, slope = lateral_offsets(fleet)
    assert d[0] == 0.0 and slope[0] == 0.0


def test_a_lane_changer_holds_its_old_lane_until_most_of_the_move() -> None:
    fleet = make_fleet([INNER.fid, INNER.fid], [40.0, 10.0], [10.0, 10.0])
    start_lane_change(fleet, 0, OUTER.fid, NETWORK, 30.0)
    occupied = occupancy(fleet, NETWORK)
    assert 0 in [j for j, _ in occupied[INNER.fid]] and 0 in [j for j, _ in occupied[OUTER.fid]]
    fleet.lat_travel[0] = 0.8 * 30.0  # past OLD_LANE_RELEASE of the move
    occupied = occupancy(fleet, NETWORK)
    assert 0 not in [j for j, _ in occupied[INNER.fid]]
    # a car parked in the strip is on no lane
    fleet.parked[1] = True
    assert 1 not in [j for j, _ in occupancy(fleet, NETWORK).get(INNER.fid, [])]


def test_lane_change_gaps_and_safety() -> None:
    fleet = make_fleet([INNER.fid, OUTER.fid, OUTER.fid], [50.0, 40.0, 90.0], [10.0, 12.0, 10.0])
    occupied = occupancy(fleet, NETWORK)
    ahead, behind, v_b, j_b = lane_change_gaps(fleet, 0, OUTER.fid, NETWORK, occupied)
    s_t = station_on(NETWORK, 50.0, INNER.fid, OUTER.fid)
    assert j_b == 1 and v_b == 12.0
    assert behind == pytest.approx(s_t - 2.0 - (40.0 + 2.0))
    assert ahead == pytest.approx(90.0 - 2.0 - (s_t + 2.0))
    assert not lane_change_safe(fleet, 0, OUTER.fid, NETWORK, occupied)  # 6 m behind: no
    fleet.s[1] = 5.0
    assert lane_change_safe(fleet, 0, OUTER.fid, NETWORK, occupancy(fleet, NETWORK))


def test_leader_index_and_the_vehicle_appended() -> None:
    fleet = make_fleet([INNER.fid], [10.0], [5.0])
    j = fleet.append(INNER.fid, 40.0, 0.0, (10.0, 2.6, 1.0), kind=1, blocker=True)
    assert (
        j == 1
        and len(fleet) == 2
        and len(fleet.plan) == 2
        and fleet.blocker.tolist()
        == [
            False,
            True,
        ]
    )
    chains = [path_chain(fleet, i, NETWORK) for i in range(2)]
    gap, _, leader = leader_gaps(fleet, chains, occupancy(fleet, NETWORK))
    assert leader[0] == 1 and gap[0] == pytest.approx(40.0 - 5.0 - 10.0 - 2.0)


def test_cone_zone_closes_the_lane_and_stays_in_it() -> None:
    pose = np.array([10.0, 5.0, 0.3])
    boxes = cone_zone_boxes(pose, 10.0, 2.6)
    assert boxes.shape == (11, 7)
    rel = boxes[:, :2] - pose[:2]
    along = rel @ np.array([np.cos(0.3), np.sin(0.3)])
    across = rel @ np.array([-np.sin(0.3), np.cos(0.3)])
    assert np.all(np.abs(along) <= 5.0) and np.all(np.abs(across) <= 1.3)


def test_stopping_and_accelerating_distances() -> None:
    assert ego_stop_distance(0.0) == 0.0
    for v in (3.0, 8.0, 13.0):
        pure = v * v / (2 * 3.0)  # at the 3 m/s^2 plateau from the first instant
        assert pure < ego_stop_distance(v) < pure + 1.3 * v  # plus the jerk-limited ramp
    assert _accelerated(0.0, 2.0) == pytest.approx((0.5 * 1.2 * 4.0, 2.4))
    distance, v = _accelerated(13.0, 2.0)  # near the limit: capped at 13.4 m/s
    assert v == pytest.approx(13.4) and distance < 13.4 * 2.0


def test_rates_are_validated() -> None:
    ScenarioRates().validate()
    with pytest.raises(ConfigError, match="cut_in"):
        ScenarioRates(cut_in=-1.0).validate()
    with pytest.raises(ConfigError, match="occluded_share"):
        ScenarioRates(occluded_share=1.5).validate()
    with pytest.raises(ConfigError, match="red_start"):
        ScenarioRates(red_start=2.0).validate()


@pytest.mark.parametrize("red", [False, True])
def test_ego_starts_to_meet_its_first_light_green_or_red(red: bool) -> None:
    """The ego starts so it reaches its first stop line (at ~9 m/s after the warm-up) on green,
    or 6-11 s after the light turned red (still red 8 s later); on a red start its lane ahead is
    empty."""
    from flowdrive_pipeline.synth.map.signals import signal_plans
    from flowdrive_pipeline.synth.traffic.spawn import WorldParams, red_before_arrival, spawn_fleet

    params = WorldParams()
    reds = 0
    for seed in range(6):
        rng = np.random.default_rng(seed)
        plans = signal_plans([j.arms for j in NETWORK.junctions], rng)
        fleet = spawn_fleet(NETWORK, params, rng, plans, red_start=red)
        lane = NETWORK.segments[int(fleet.seg[0])]
        arrival = params.warmup_s + (lane.stop_s - fleet.s[0]) / 9.0
        plan = plans[lane.junction]
        if red:
            ahead = (fleet.seg[1:] == lane.fid) & (fleet.s[1:] > fleet.s[0])
            assert not ahead.any()
        if red and red_before_arrival(plan, lane.arm, arrival):
            assert plan.is_red(lane.arm, arrival)
            reds += 1
        else:  # green starts, and red ones where the town's plans have no such light
            assert plan.time_to_red(lane.arm, arrival) >= 6.0
    assert reds >= (4 if red else 0)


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


def test_drivers_brake_for_where_a_walking_jaywalker_will_be() -> None:
    """A walking jaywalker also counts `ANTICIPATE` s ahead on its line (0.5 s steps, clipped at
    its end); standing ones and sidewalk walkers do not: so the ego stops for one stepping out
    from the kerb while it is still 3 m outside its lane."""
    from flowdrive_pipeline.synth.map.polyline import Polyline, resample
    from flowdrive_pipeline.synth.traffic.agents import JAYWALKER, WALKER, Pedestrians
    from flowdrive_pipeline.synth.traffic.scenarios.jaywalkers import (
        ANTICIPATE,
        anticipated_jaywalkers,
    )

    x, y, h = OUTER.line.pose_at(80.0)
    left = np.array([-np.sin(h), np.cos(h)])
    kerb = np.array([x, y]) - 5.0 * left  # (2,) on the sidewalk beside the outer lane
    crossing = Polyline(resample(np.stack([kerb, kerb + 4.0 * LANE_WIDTH * left])))
    peds = Pedestrians(
        [crossing, crossing, crossing],
        np.array([JAYWALKER, JAYWALKER, WALKER]),
        np.zeros(3),
        np.ones(3),
        np.full(3, 1.5),
        np.array([True, False, True]),
        np.zeros(3),
    )
    ahead = anticipated_jaywalkers(peds)  # (H, 2) of the walking jaywalker only
    steps = int(ANTICIPATE / 0.5)
    assert ahead.shape == (steps, 2)
    along = (ahead - kerb) @ left
    np.testing.assert_allclose(along, 1.5 * 0.5 * np.arange(1, steps + 1), atol=1e-6)
    fleet = make_fleet([OUTER.fid], [50.0], [10.0])
    chain = path_chain(fleet, 0, NETWORK)
    now = peds.poses()[:1, :2]
    assert pedestrian_gap(chain, NETWORK, now, 1.0, 2.0) == FAR  # 5 m from its path
    gap = pedestrian_gap(chain, NETWORK, np.concatenate([now, ahead]), 1.0, 2.0)
    # within 2 m of the path from 28.4 m along (1.25 m off it): the first 1 m sample, less the
    # front (2 m) and 1 m
    assert gap == pytest.approx(29.0 - 2.0 - 1.0)
    peds.s[0] = crossing.length  # across: nothing left to anticipate but its end point
    assert np.allclose(anticipated_jaywalkers(peds), crossing.points[-1], atol=1e-6)


@pytest.mark.parametrize("armed, overtakes", [((), True), (("cut_in",), True),
                                              (("lead_brake",), False)])
def test_the_ego_overtakes_unless_a_lead_brake_is_being_set_up(
    armed: tuple[str, ...], overtakes: bool
) -> None:
    """Behind a slow leader (4 m/s, 21 m ahead) the ego asks for the other lane, also while a
    cut-in is armed; not while a lead brake is, whose leader is the car to brake."""
    from flowdrive_pipeline.synth.traffic import expert as ex
    from flowdrive_pipeline.synth.traffic.scenarios.director import KINDS
    from flowdrive_pipeline.synth.traffic.world import plan_step, start_world

    world = start_world(NETWORK, np.random.default_rng(0))
    fleet = make_fleet([INNER.fid, INNER.fid], [40.0, 65.0], [12.0, 4.0])
    world.fleet = world.scenarios.fleet = fleet
    world.v0_cache = np.full(2, np.nan)
    world.scenarios.armed = {kind: 0.0 for kind in armed}
    world.scenarios.next_arm = dict.fromkeys(KINDS, np.inf)  # nothing else armed meanwhile
    expert = world.expert = world.scenarios.expert = ex.Expert(np.random.default_rng(0))
    straight = next(c for c in INNER.successors if NETWORK.segments[c].turn == "straight")
    expert.seen_lane, expert.target_connector = INNER.fid, straight
    fleet.plan[0] = ex.plan_from(NETWORK, straight, expert.rng)
    plan_step(world, NETWORK, 100)
    assert (expert.overtook_from == INNER.fid) == overtakes


def _sim_with(fleet: Fleet, t: float = 10.0):  # a director state over a hand-built fleet
    from flowdrive_pipeline.synth.traffic.world import start_world

    world = start_world(NETWORK, np.random.default_rng(0))
    world.fleet = world.scenarios.fleet = fleet
    world.scenarios.t = t
    return world.scenarios


@pytest.mark.parametrize("hold, closes", [(0.0, False), (25.0, True)])
def test_a_blockage_never_closes_the_road_beside_another(hold: float, closes: bool) -> None:
    """Cones stand in the inner lane 200 m on: no lane of that road takes a second blockage,
    not even far from the first; a double-parked car blocks only until it leaves."""
    from flowdrive_pipeline.synth.traffic.scenarios.obstacles import _road_stays_open

    fleet = make_fleet([INNER.fid], [20.0], [10.0])
    assert _road_stays_open(_sim_with(fleet), OUTER.fid)
    fleet.append(INNER.fid, 200.0, 0.0, (4.8, 1.95, 1.7), hold_until=10.0 + hold)
    sim = _sim_with(fleet)
    assert _road_stays_open(sim, OUTER.fid) != closes
    assert _road_stays_open(sim, INNER.fid)  # its own lane: lane_free's spacing decides there
    fleet.blocker[1] = True
    assert not _road_stays_open(sim, OUTER.fid)


def test_traffic_does_not_change_into_a_lane_blocked_ahead() -> None:
    """A car on the inner lane wants the outer one (whim rate huge); a broken-down car stands on
    the outer lane ahead of it: it stays, where it would change with the outer lane free."""
    from flowdrive_pipeline.synth.traffic.scenarios.lane_changes import traffic_lane_changes

    for blocked in (False, True):
        fleet = make_fleet([INNER.fid, INNER.fid], [10.0, 30.0], [0.0, 10.0])
        if blocked:
            fleet.append(OUTER.fid, 120.0, 0.0, (4.8, 1.95, 1.7), blocker=True)
        sim = _sim_with(fleet)
        sim.rates = ScenarioRates(traffic_lane_changes=1e9)
        occupied = occupancy(fleet, NETWORK)
        n = len(fleet)
        traffic_lane_changes(sim, occupied, np.full(n, FAR), np.full(n, -1))
        assert (fleet.seg[1] == OUTER.fid) != blocked, blocked


@pytest.mark.parametrize("kind, lane, s, in_play", [
    ("cut_in", "outer", 60.0, True),  # beside and ahead of the ego
    ("cut_in", "inner", 60.0, False),  # in the ego's lane: a leader, no cut-in
    ("cut_in", "outer", 25.0, False),  # the ego has passed it
    ("lead_brake", "inner", 160.0, False),  # drove off 120 m ahead
    ("lead_brake", "inner", 120.0, True),
])  # fmt: skip
def test_a_slow_car_that_can_no_longer_serve_its_scenario_is_let_go(
    kind: str, lane: str, s: float, in_play: bool
) -> None:
    from flowdrive_pipeline.synth.traffic.scenarios.director import _helper_in_play

    fid = INNER.fid if lane == "inner" else OUTER.fid
    fleet = make_fleet([INNER.fid, fid], [40.0, s], [10.0, 4.0])
    sim = _sim_with(fleet)
    sim.helper[kind] = 1
    poses = fleet_poses(fleet, SegmentTable(NETWORK))
    assert _helper_in_play(sim, poses, kind) == in_play


@pytest.mark.parametrize("s, v, walker, safe", [
    (81.0, 10.0, True, True),  # half past: its rear is past in 0.2 s, the walker needs 2.4 s
    (81.0, 1.0, True, False),  # slow: still on the crossing when the walker gets there
    (81.0, 10.0, False, False),  # without the walker's timing a car on the crossing blocks
    (77.0, 10.0, True, False),  # 3 m before: it brakes for the walker, stops on the crossing
])  # fmt: skip
def test_a_jaywalker_steps_out_right_behind_a_passing_car(
    s: float, v: float, walker: bool, safe: bool
) -> None:
    from flowdrive_pipeline.synth.traffic.scenarios.jaywalkers import crossing_safe

    fleet = make_fleet([INNER.fid, OUTER.fid], [20.0, s], [8.0, v])  # the ego far behind
    sim = _sim_with(fleet)
    poses = fleet_poses(fleet, SegmentTable(NETWORK))
    x, y, h = OUTER.line.pose_at(80.0)  # the crossing, across the outer lane at station 80
    right = np.array([np.sin(h), -np.cos(h)])
    start = np.array([x, y]) + (fleet.width[1] / 2 + 0.5 + 1.5 * 2.4) * right  # 2.4 s away
    point = np.array([x, y]) - (LANE_WIDTH / 2) * right  # the divider side of the lane
    timing = (start, 1.5) if walker else None
    assert crossing_safe(sim, poses, point, True, timing) == safe
