"""Jaywalkers: drivers brake for where one will be; one steps out right behind a passing car."""

from __future__ import annotations

import numpy as np
import pytest

from flowdrive_pipeline.synth.map.roads import LANE_WIDTH
from flowdrive_pipeline.synth.traffic.fleet import FAR, SegmentTable, path_chain
from flowdrive_pipeline.synth.traffic.following import pedestrian_gap
from flowdrive_pipeline.synth.traffic.world import fleet_poses
from tests.synth.traffic.fleets import INNER, NETWORK, OUTER, make_fleet, sim_with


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
    sim = sim_with(fleet)
    poses = fleet_poses(fleet, SegmentTable(NETWORK))
    x, y, h = OUTER.line.pose_at(80.0)  # the crossing, across the outer lane at station 80
    right = np.array([np.sin(h), -np.cos(h)])
    start = np.array([x, y]) + (fleet.width[1] / 2 + 0.5 + 1.5 * 2.4) * right  # 2.4 s away
    point = np.array([x, y]) - (LANE_WIDTH / 2) * right  # the divider side of the lane
    timing = (start, 1.5) if walker else None
    assert crossing_safe(sim, poses, point, True, timing) == safe
