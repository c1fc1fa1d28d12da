"""Scene fields against a direct evaluation of eq. 2 and 3 at sample cells of a hand-built
scene (the route geometry and distances are worked out by hand in the comments)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely

from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.fields.potentials import FieldGrid, RouteCenterlines, lane_attraction_field
from flowdrive_pipeline.fields.scene_fields import (
    FieldParams,
    check_targets,
    grid_reach,
    local_reference,
    risk_agents,
    scene_fields,
)
from flowdrive_pipeline.navsim.map_api import MapAPI
from flowdrive_pipeline.navsim.scene import Scene

from .conftest import AGENTS, CONNECTOR_LENGTH, route_map, route_scene

PARAMS = FieldParams(sigma=10.0, eta=1.0, k_lat=1.0, k_lon=10.0, sigma_unit="m",
                     risk_scale=2.0)


def _cell(grid: FieldGrid, x: float, y: float) -> tuple[int, int]:
    """Index of the cell whose centre is at ego-frame (x, y)."""
    return int((x - grid.x_min) / grid.resolution), int((y - grid.y_min) / grid.resolution)


def test_risk_agents_exclude_the_ego() -> None:
    np.testing.assert_allclose(risk_agents(route_scene().current.annotations), AGENTS)


@pytest.mark.parametrize("x, y", [(0.5, 0.5), (10.5, 3.5), (-20.5, 20.5), (31.5, -31.5)])
def test_u_risk_matches_eq2(route: tuple[Scene, MapAPI], x: float, y: float) -> None:
    scene, map_api = route
    out = scene_fields(scene, map_api, PARAMS)
    direct = sum(math.exp(-((x - ax) ** 2 + (y - ay) ** 2) / (2 * 10.0**2)) for ax, ay in AGENTS)
    assert math.isclose(out["u_risk_raw"][_cell(PARAMS.grid, x, y)], direct, rel_tol=1e-5)


# (ego x, ego y) -> expected U_lane; global = ego + (50, 2) since the ego heading is 0.
# The route path from the ego's lane is lane 1 -> connector 100 -> lane 2, L = 100 + connector.
LANE_CASES = [
    # global (75.5, 3.5): nearest lane 2 (d 0.5), s = 50 + connector + 15.5
    (25.5, 1.5, 0.5 * 0.5**2 + 10 * (50 - 15.5)),
    # global (29.5, 0.5): nearest lane 1 (d 0.5), s = 29.5, L = 50 + connector + lane 2
    (-20.5, -1.5, 0.5 * 0.5**2 + 10 * (50 + CONNECTOR_LENGTH + 50 - 29.5)),
    # global (29.5, 22.5): lane 1 at d 22.5 beats the connector (30.4) and lane 2 (35.7);
    # off-route lane 3 (d 42.5) is ignored anyway
    (-20.5, 20.5, 0.5 * 22.5**2 + 10 * (50 + CONNECTOR_LENGTH + 50 - 29.5)),
    # global (29.5, -17.5): off-route lane 3 is 2.5 m away but only route lanes attract: d 17.5
    (-20.5, -19.5, 0.5 * 17.5**2 + 10 * (50 + CONNECTOR_LENGTH + 50 - 29.5)),
]


@pytest.mark.parametrize("x, y, expected", LANE_CASES)
def test_u_lane_matches_eq3(route: tuple[Scene, MapAPI], x: float, y: float,
                            expected: float) -> None:
    scene, map_api = route
    out = scene_fields(scene, map_api, PARAMS)
    assert math.isclose(out["u_lane_raw"][_cell(PARAMS.grid, x, y)], expected, rel_tol=1e-5)


def test_stored_fields_are_bounded_and_flows_are_their_gradients(
        route: tuple[Scene, MapAPI]) -> None:
    scene, map_api = route
    out = scene_fields(scene, map_api, PARAMS)
    assert out["u_risk"].shape == (64, 64) and out["flow_lane"].shape == (2, 64, 64)
    np.testing.assert_allclose(out["u_risk"], np.minimum(out["u_risk_raw"] / 2.0, 1.0), rtol=1e-6)
    lane = out["u_lane_raw"].astype(np.float64)
    np.testing.assert_allclose(out["u_lane"], np.minimum((lane - lane.min()) / 1000.0, 1.0),
                               atol=1e-5)
    for name in ("u_risk", "u_lane"):
        assert out[name].min() >= 0.0 and out[name].max() <= 1.0
    gx, gy = np.gradient(out["u_lane"].astype(np.float64), 1.0)
    np.testing.assert_allclose(out["flow_lane"], -np.stack([gx, gy]), atol=1e-5)
    # flow near the route points forward (+x, lower remaining length) and towards the lane
    i, j = _cell(PARAMS.grid, -20.5, 5.5)  # global (29.5, 7.5): left of lane 1
    assert out["flow_lane"][0, i, j] > 0 and out["flow_lane"][1, i, j] < 0


def test_sigma_in_cells_scales_with_resolution(route: tuple[Scene, MapAPI]) -> None:
    scene, map_api = route
    grid = FieldGrid(resolution=2.0)
    in_cells = scene_fields(scene, map_api, FieldParams(sigma=5.0, sigma_unit="cells", grid=grid))
    in_m = scene_fields(scene, map_api, FieldParams(sigma=10.0, sigma_unit="m", grid=grid))
    np.testing.assert_allclose(in_cells["u_risk_raw"], in_m["u_risk_raw"])


def test_sigma_in_bev_pixels_is_a_quarter_metre_each(route: tuple[Scene, MapAPI]) -> None:
    """The default unit: 10 pixels of the 0.25 m TransFuser BEV raster = 2.5 m, whatever the
    field grid's own resolution."""
    scene, map_api = route
    grid = FieldGrid(resolution=2.0)
    in_px = scene_fields(scene, map_api, FieldParams(sigma=10.0, sigma_unit="bev_px", grid=grid))
    in_m = scene_fields(scene, map_api, FieldParams(sigma=2.5, sigma_unit="m", grid=grid))
    np.testing.assert_allclose(in_px["u_risk_raw"], in_m["u_risk_raw"])
    assert FieldParams().sigma_unit == "bev_px" and FieldParams().sigma_m == 2.5


def test_scene_without_route_fails_with_a_reason() -> None:
    with pytest.raises(DataError, match="no route lanes"):
        scene_fields(route_scene(roadblocks=(999,)), route_map(), PARAMS)


def _right_turn_loop() -> shapely.LineString:
    """A route that turns right at x = 20 and, 500 m later, comes back round the block to end
    10 m right of the ego (the shape of the demo world's saturated right-turn scenes):
    east to (20, 0), south to (20, -150), west to (-130, -150), north to (-130, -10),
    east to (-6, -10)."""
    return shapely.LineString([(-60, 0), (20, 0), (20, -150), (-130, -150), (-130, -10),
                               (-6, -10)])


def test_lane_progress_on_a_looping_right_turn_uses_the_stretch_near_the_ego() -> None:
    path = _right_turn_loop()
    grid = FieldGrid()
    cells = grid.centres()
    # before the fix (projection on the whole path): the cells near the route's return get
    # L - s ~ 0 and become the grid minimum; the ego's own lane ahead is ~5,000 above it
    whole = lane_attraction_field(cells, RouteCenterlines(np.array([path]), path), 1.0, 10.0)
    u_whole = np.minimum((whole - whole.min()) / 1000.0, 1.0)
    assert (u_whole >= 1.0).mean() > 0.5  # the failure the issue saw
    reference, beyond = local_reference(path, 2 * grid_reach(grid))
    assert reference.length < path.length and beyond > 300  # the return pass is cut off
    local = lane_attraction_field(cells, RouteCenterlines(np.array([path]), reference, beyond),
                                  1.0, 10.0)
    u_local = np.minimum((local - local.min()) / 1000.0, 1.0)
    assert (u_local >= 1.0).mean() < 0.1
    # the minimum lies on the route ahead (after the turn, x = 20, y < 0), not at the return
    i, j = np.unravel_index(local.argmin(), local.shape)
    x, y = cells[i, j]
    assert abs(x - 20) < 2 and y < -20
    # L - s is unchanged where the whole-path projection was right (on the ego's lane)
    i0, j0 = 32, 32  # cell centre (0.5, 0.5)
    assert math.isclose(local[i0, j0], whole[i0, j0], rel_tol=1e-9)
    # progress decreases along the ego's lane and into the turn
    along = lane_attraction_field(np.array([[-20.0, 0.0], [0.0, 0.0], [19.0, 0.0],
                                            [20.0, -20.0]]),
                                  RouteCenterlines(np.array([path]), reference, beyond), 1.0, 10.0)
    assert np.all(np.diff(along) < 0)


def _targets(u_lane: np.ndarray) -> dict[str, np.ndarray]:
    return {"u_risk": np.zeros((4, 4)), "u_lane": u_lane, "u_lane_raw": u_lane * 1000.0}


def test_check_targets_rejects_nan_constant_and_saturated_grids() -> None:
    ramp = np.linspace(0.0, 1.0, 16).reshape(4, 4)
    check_targets("ok", _targets(ramp))  # a quarter at most saturated: fine
    bad = ramp.copy()
    bad[1, 1] = np.nan
    with pytest.raises(DataError, match="u_lane has 1 non-finite"):
        check_targets("t", _targets(bad))
    with pytest.raises(DataError, match="constant"):
        check_targets("t", _targets(np.full((4, 4), 0.3)))
    saturated = np.ones((4, 4))
    saturated[0, :3] = 0.0
    with pytest.raises(DataError, match="saturated .* on 81% of the grid"):
        check_targets("t", _targets(saturated))
    risk = {**_targets(ramp), "u_risk": np.ones((4, 4))}
    with pytest.raises(DataError, match="u_risk is constant"):
        check_targets("t", risk)


def test_nan_eta_fails_the_scene_with_a_reason(route: tuple[Scene, MapAPI]) -> None:
    # validate() refuses eta = nan at the CLI; a scene computed with it anyway fails by name
    scene, map_api = route
    params = FieldParams(sigma=10.0, eta=float("nan"))
    with pytest.raises(DataError, match="u_risk has .* non-finite cells"):
        scene_fields(scene, map_api, params)
