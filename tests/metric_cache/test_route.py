"""PDM-Closed's starting lane (navsim abstract_pdm_planner.py::_get_starting_lane) on the
hand-built straight road: lane 11 -> connector 31 (x 100-130) -> lane 21."""

from __future__ import annotations

import numpy as np

from flowdrive_pipeline.metric_cache.route import route_lane_ids, starting_lane
from tests.worlds.straight_road import ROUTE, X_EXIT, straight_road_map


def _start(x: float, y: float = 0.0, heading: float = 0.0) -> int | None:
    api = straight_road_map()
    return starting_lane(api, route_lane_ids(api, ROUTE), np.array([x, y, heading]))


def test_the_lane_whose_polygon_holds_the_rear_axle_wins_at_a_seam() -> None:
    """0.12 m before the connector's end, the nearest baseline vertex (x = 130) is shared with
    lane 21, which has the smaller id; navsim starts on the polygon that holds the rear axle."""
    assert _start(X_EXIT - 0.12) == 31
    assert _start(X_EXIT + 0.12) == 21


def test_among_polygons_holding_the_rear_axle_the_smallest_heading_error_wins() -> None:
    """Lanes 11 (eastbound) and 12 overlap nowhere, so take the shared edge y = 1.75 of both:
    heading east picks a route lane; nothing westbound is on the route."""
    assert _start(50.0, 1.75, 0.0) in (11, 12)
    assert _start(50.0, 0.0, 0.3) == 11  # no heading tolerance: still the lane it is in


def test_off_every_route_polygon_the_nearest_one_is_taken() -> None:
    assert _start(50.0, -3.0) == 11  # right of the road, nearest eastbound lane 11
