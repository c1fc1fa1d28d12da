"""Map validity of every synthetic town (ids, topology, polygons) and the turn table."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from flowdrive_pipeline.navsim import map_api as m
from flowdrive_pipeline.navsim.scene import MAP_LOCATIONS
from flowdrive_pipeline.synth.map.roads import LAYOUTS, turn_of
from flowdrive_pipeline.synth.map.town import build_network


def test_every_navsim_location_has_a_town() -> None:
    assert set(LAYOUTS) == set(MAP_LOCATIONS)


@pytest.mark.parametrize("location", MAP_LOCATIONS)
def test_ids_are_integers_and_unique_across_layers(location: str) -> None:
    layers = build_network(location).map_api.layers
    assert set(layers) == set(m.MAP_LAYERS)
    fids = np.concatenate([layer.fid for layer in layers.values()])
    assert fids.dtype.kind == "i"
    assert len(fids) == len(set(fids.tolist()))  # lanes and connectors disjoint, and the rest


@pytest.mark.parametrize("location", ["sg-one-north", "us-ma-boston"])
def test_topology_columns_point_at_existing_objects(location: str) -> None:
    api = build_network(location).map_api
    lanes = set(api.layer(m.LANES).fid.tolist())
    conns = api.layer(m.LANE_CONNECTORS)
    assert set(conns.column("exit_lane_fid").tolist()) <= lanes
    assert set(conns.column("entry_lane_fid").tolist()) <= lanes
    groups = set(api.layer(m.LANE_GROUPS).fid.tolist())
    lgc = api.layer(m.LANE_GROUP_CONNECTORS)
    assert set(lgc.column("from_lane_group_fid").tolist()) <= groups
    assert set(lgc.column("to_lane_group_fid").tolist()) <= groups
    assert set(lgc.column("intersection_fid").tolist()) <= set(
        api.layer(m.INTERSECTIONS).fid.tolist()
    )
    assert set(conns.column("lane_group_connector_fid").tolist()) == set(lgc.fid.tolist())
    stops = set(api.layer(m.STOP_POLYGONS).fid.tolist())
    assert all(int(s) in stops for s in conns.column("traffic_light_stop_line_fids"))
    boundaries = set(api.layer(m.BOUNDARIES).fid.tolist())
    lane_layer = api.layer(m.LANES)
    assert set(lane_layer.column("left_boundary_fid").tolist()) <= boundaries
    assert set(lane_layer.column("right_boundary_fid").tolist()) <= boundaries


@pytest.mark.parametrize("location", ["sg-one-north", "us-nv-las-vegas-strip"])
def test_one_dense_baseline_path_per_lane_and_connector(location: str) -> None:
    api = build_network(location).map_api
    paths = api.layer(m.BASELINE_PATHS)
    lane_ids = paths.column("lane_fid")
    conn_ids = paths.column("lane_connector_fid")
    assert np.all(np.isnan(lane_ids) != np.isnan(conn_ids))  # exactly one of the two per row
    assert sorted(lane_ids[~np.isnan(lane_ids)].astype(int).tolist()) == sorted(
        api.layer(m.LANES).fid.tolist()
    )
    assert sorted(conn_ids[~np.isnan(conn_ids)].astype(int).tolist()) == sorted(
        api.layer(m.LANE_CONNECTORS).fid.tolist()
    )
    spacing = np.concatenate(
        [
            np.linalg.norm(np.diff(shapely.get_coordinates(g), axis=0), axis=1)
            for g in paths.geometry
        ]
    )
    assert spacing.max() <= 0.5 + 1e-6


@pytest.mark.parametrize("location", MAP_LOCATIONS)
def test_intersections_cover_connector_polygons_and_lanes_hold_their_paths(location: str) -> None:
    network = build_network(location)
    junctions = shapely.union_all(network.map_api.layer(m.INTERSECTIONS).geometry)
    assert all(junctions.contains(c.polygon) for c in network.connectors)
    assert all(
        lane.polygon.buffer(1e-6).contains(shapely.LineString(lane.line.points))
        for lane in network.lanes
    )
    # every lane can be left (no dead ends), and every junction is a 4-way or a T
    assert all(lane.successors for lane in network.lanes)
    assert {len(j.arms) for j in network.junctions} <= {3, 4}


def test_towns_have_curved_roads_and_all_turn_kinds() -> None:
    network = build_network("us-ma-boston")
    assert max(np.abs(lane.line.curvature).max() for lane in network.lanes) > 0.005
    assert {c.turn for c in network.connectors} == {"straight", "left", "right"}
    lights = network.map_api.layer(m.LANE_CONNECTORS).column("traffic_light_stop_line_fids")
    assert all(str(v) for v in lights)


@pytest.mark.parametrize(
    ("arm_in", "arm_out", "turn"),
    [
        (0, 2, "straight"),  # from the east arm out of the west arm
        (0, 3, "left"),  # westbound turning south
        (0, 1, "right"),  # westbound turning north
        (3, 1, "straight"),
        (3, 0, "right"),
        (3, 2, "left"),
        (1, 1, "uturn"),
    ],
)
def test_turn_of(arm_in: int, arm_out: int, turn: str) -> None:
    assert turn_of(arm_in, arm_out) == turn


def test_conflicts_cross_but_opposite_straights_do_not() -> None:
    network = build_network("us-ma-boston")
    junction = next(j for j in network.junctions if len(j.arms) == 4)
    conns = [c for c in network.connectors if c.junction == junction.index]
    east_straight = next(c for c in conns if c.arm == 0 and c.turn == "straight")
    west_straight = next(c for c in conns if c.arm == 2 and c.turn == "straight")
    north_straight = next(c for c in conns if c.arm == 1 and c.turn == "straight")
    west_left = next(c for c in conns if c.arm == 2 and c.turn == "left")
    assert west_straight.fid not in network.conflicts[east_straight.fid]
    assert north_straight.fid in network.conflicts[east_straight.fid]
    assert west_left.fid in network.conflicts[east_straight.fid]
