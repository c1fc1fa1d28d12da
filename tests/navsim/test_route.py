from __future__ import annotations

import numpy as np
import pytest
import shapely

from flowdrive_pipeline.navsim.map_api import MapAPI
from flowdrive_pipeline.navsim.route import (
    DEFAULT_SPEED_LIMIT_MPS,
    baseline_coordinates,
    baseline_path,
    connector_stop_lines,
    is_lane_connector,
    lane_connector_ids_by_light,
    lane_polygons,
    lane_predecessors,
    lane_successors,
    roadblock_successors,
    route_lane_ids,
    speed_limits,
)


def test_route_lanes_include_connectors_of_route_roadblock_connectors(tiny_map: MapAPI) -> None:
    # route: roadblock 10 -> roadblock connector 20 -> roadblock 11 (as OpenScene lists it)
    assert route_lane_ids(tiny_map, [10, 20, 11]).tolist() == [1, 2, 100]
    assert route_lane_ids(tiny_map, ["10", "21", "12"]).tolist() == [1, 3, 101]
    assert route_lane_ids(tiny_map, []).tolist() == []
    assert is_lane_connector(tiny_map, [1, 100, 2]).tolist() == [False, True, False]


def test_baseline_paths_by_lane_and_connector(tiny_map: MapAPI) -> None:
    assert baseline_path(tiny_map, 2).equals(shapely.LineString([(60, 2), (110, 2)]))
    assert baseline_path(tiny_map, 100).equals(shapely.LineString([(50, 2), (55, 2), (60, 2)]))
    with pytest.raises(KeyError, match="no baseline path for lane or connector 999"):
        baseline_path(tiny_map, 999)


def test_polygons_and_speed_limits(tiny_map: MapAPI) -> None:
    polygons = lane_polygons(tiny_map, [2, 101, 999])
    assert polygons[0].equals(shapely.box(60, 0, 110, 4))
    assert polygons[1].equals(shapely.box(50, 0, 54, 20)) and polygons[2] is None
    np.testing.assert_array_equal(
        speed_limits(tiny_map, [1, 2, 100, 999]), [15.0, DEFAULT_SPEED_LIMIT_MPS, 10.0, 15.0]
    )


def test_graphs(tiny_map: MapAPI) -> None:
    successors = lane_successors(tiny_map)
    assert successors[1] == (100, 101) and successors[100] == (2,) and successors[101] == (3,)
    assert 2 not in successors
    assert lane_predecessors(tiny_map)[3] == (101,)
    assert roadblock_successors(tiny_map) == {10: (20, 21), 20: (11,), 21: (12,)}


def test_lights_and_stop_lines(tiny_map: MapAPI) -> None:
    lights = ((100, True), (101, False))
    assert lane_connector_ids_by_light(lights).tolist() == [100]
    assert lane_connector_ids_by_light(lights, is_red=False).tolist() == [101]
    assert connector_stop_lines(tiny_map) == {100: (300, 301)}


def test_graph_is_built_once_per_map(tiny_map: MapAPI) -> None:
    assert lane_successors(tiny_map) is lane_successors(tiny_map)


def test_text_id_columns_are_compared_as_integers(tiny_map: MapAPI) -> None:
    lanes = tiny_map.layers["lanes_polygons"]
    lanes.attributes["lane_group_fid"] = np.array(["10", "11", None], dtype=object)
    assert lanes.id_column("lane_group_fid").tolist() == [10, 11, -1]
    assert route_lane_ids(tiny_map, [11]).tolist() == [2]


def test_baseline_coordinates_of_every_lane_and_connector(tiny_map: MapAPI) -> None:
    coords = baseline_coordinates(tiny_map)
    assert coords is baseline_coordinates(tiny_map)  # built once per map
    for fid, points in coords.items():
        np.testing.assert_array_equal(points, shapely.get_coordinates(baseline_path(tiny_map, fid)))
    ids = route_lane_ids(tiny_map, [int(i) for i in tiny_map.layer("lanes_polygons").id_column(
        "lane_group_fid")])
    assert set(ids.tolist()) <= set(coords)
