from __future__ import annotations

import numpy as np
import pytest

from flowdrive_pipeline.synth.map.roads import ARM_VECTORS
from flowdrive_pipeline.synth.map.signals import (
    APPROACH_S,
    GREEN_S,
    HEAD_NAMES,
    POLE_NAME,
    WALK_S,
    YELLOW_S,
    SignalHead,
    SignalPlan,
    signal_boxes,
    signal_heads,
    signal_plans,
)


def test_phases_in_order_with_all_red_and_walk() -> None:
    plan = SignalPlan(((0, 2), (1, 3)), offset=0.0)
    assert plan.cycle == pytest.approx(2 * APPROACH_S + WALK_S)
    assert not plan.is_red(0, 0.0) and not plan.is_red(2, 0.0) and plan.is_red(1, 0.0)
    assert plan.time_to_red(0, 1.0) == pytest.approx(GREEN_S + YELLOW_S - 1.0)
    assert not plan.is_red(0, GREEN_S + 0.5)  # yellow is logged as not red
    assert plan.is_red(0, GREEN_S + YELLOW_S + 0.1)  # all-red gap: everyone red
    assert plan.is_red(1, GREEN_S + YELLOW_S + 0.1)
    assert not plan.is_red(1, APPROACH_S + 0.1)
    walk_start = 2 * APPROACH_S
    assert plan.walk_remaining(walk_start + 2.0) == pytest.approx(WALK_S - 2.0)
    assert all(plan.is_red(a, walk_start + 2.0) for a in range(4))
    assert plan.walk_remaining(1.0) == 0.0


def test_offset_shifts_the_cycle() -> None:
    plan = SignalPlan(((0,), (1,)), offset=APPROACH_S)
    assert plan.is_red(0, 0.0) and not plan.is_red(1, 0.0)


def test_plans_pair_opposite_arms() -> None:
    plans = signal_plans([[0, 1, 2, 3], [0, 1, 2]], np.random.default_rng(0))
    assert sorted(map(sorted, plans[0].phases)) == [[0, 2], [1, 3]]
    assert sorted(map(sorted, plans[1].phases)) == [[0, 2], [1]]


# --- signal heads the sensors see -------------------------------------------------------------


@pytest.fixture(scope="module")
def town() -> tuple:
    from flowdrive_pipeline.synth.map.town import build_network
    from flowdrive_pipeline.synth.sensors.camera import build_render_map

    network = build_network("us-ma-boston")
    return network, build_render_map(network.map_api), signal_heads(network)


def _stopped_at_line(network, junction: int = 4) -> tuple[np.ndarray, int, int]:
    """Ego pose 4.5 m before the stop line of the outer lane of an approach; (pose, j, arm)."""
    j = network.junctions[junction]
    arm = sorted(j.incoming)[0]
    lane = network.segments[j.incoming[arm][-1]]
    return lane.line.pose_at(lane.stop_s - 4.5), j.index, arm


def _lamp_pixel(head: SignalHead, lamp: int, pose: np.ndarray, rig) -> tuple[int, int]:
    """(row, col) of the centre of lens `lamp` (0 red, 1 yellow, 2 green) in the image."""
    from flowdrive_pipeline.synth.sensors.camera import project, world_to_camera

    yaw = head.head[6]
    face = head.head[:3] + head.head[3] / 2 * np.array([np.cos(yaw), np.sin(yaw), 0.0])
    face[2] += (0.38, 0.0, -0.38)[lamp]
    cam = world_to_camera(pose, rig) @ np.append(face, 1.0)
    u, v = project(cam[None, :3], rig.intrinsic)[0]
    return int(v), int(u)


def test_every_approach_has_a_head_facing_it_on_the_far_side(town) -> None:
    network, _, heads = town
    approaches = {(j.index, arm) for j in network.junctions for arm in j.incoming}
    assert {(h.junction, h.arm) for h in heads} == approaches
    for h in heads:
        travel = -ARM_VECTORS[h.arm]
        centre = network.junctions[h.junction].centre
        assert (h.pole[:2] - centre) @ travel > 15.0  # beyond the junction box
        facing = np.array([np.cos(h.head[6]), np.sin(h.head[6])])
        assert facing @ travel == pytest.approx(-1.0)  # lamps face the approaching traffic


def test_front_camera_lamp_pixels_follow_the_light_state(town) -> None:
    from flowdrive_pipeline.synth.sensors.camera import render_camera
    from flowdrive_pipeline.synth.sensors.rigs import default_camera_rigs

    network, render_map, heads = town
    pose, junction, arm = _stopped_at_line(network)
    rig = default_camera_rigs(640, 360)["CAM_F0"]
    head = next(h for h in heads if (h.junction, h.arm) == (junction, arm))
    red_px, green_px = _lamp_pixel(head, 0, pose, rig), _lamp_pixel(head, 2, pose, rig)
    images = {}
    for state in ("red", "green"):
        boxes, names = signal_boxes(heads, {(junction, arm): state})
        images[state] = render_camera(render_map, boxes, names, pose, rig).astype(int)
    red_on, green_on = images["red"][red_px], images["green"][green_px]
    assert red_on[0] > 200 and red_on[1] < 80  # lit red
    assert green_on[1] > 200 and green_on[0] < 80  # lit green
    assert images["green"][red_px][0] < 120 and images["red"][green_px][1] < 120  # unlit
    no_heads = render_camera(render_map, np.zeros((0, 7)), [], pose, rig).astype(int)
    assert np.abs(no_heads[red_px] - red_on).sum() > 150  # the lamp is not the backdrop


def test_unsignalised_approaches_have_no_head(town) -> None:
    _, _, heads = town
    boxes, names = signal_boxes(heads, {(heads[0].junction, heads[0].arm): "yellow"})
    assert names == [POLE_NAME, HEAD_NAMES["yellow"]] and boxes.shape == (2, 7)


def test_lidar_sees_the_signal_pole(town) -> None:
    from flowdrive_pipeline.synth.sensors.lidar import CLASS_INTENSITY, cast_lidar, lidar_to_world

    network, render_map, heads = town
    pose, junction, arm = _stopped_at_line(network)
    boxes, names = signal_boxes(heads, {(junction, arm): "red"})
    cloud = cast_lidar(render_map, boxes, pose, np.random.default_rng(0), names=names)
    world = cloud[:, :3] @ lidar_to_world(pose)[:3, :3].T + lidar_to_world(pose)[:3, 3]
    pole = next(h for h in heads if (h.junction, h.arm) == (junction, arm)).pole
    on_pole = (np.linalg.norm(world[:, :2] - pole[:2], axis=1) < 0.3) & (world[:, 2] > 0.5)
    assert on_pole.sum() >= 3
    assert np.allclose(cloud[on_pole, 3], CLASS_INTENSITY[POLE_NAME], atol=10.0)


def test_state_names_the_lit_lamp() -> None:
    plan = SignalPlan(((0, 2), (1, 3)), offset=0.0)
    assert plan.state(0, 1.0) == "green"
    assert plan.state(0, GREEN_S + 1.0) == "yellow"
    assert plan.state(0, GREEN_S + YELLOW_S + 0.5) == "red" and plan.state(1, 1.0) == "red"
    for t in np.linspace(0.0, plan.cycle, 97):
        assert (plan.state(0, t) == "red") == plan.is_red(0, t)
