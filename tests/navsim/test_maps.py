from __future__ import annotations

import os

import numpy as np
import pytest
import shapely

from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.navsim import map_api as m
from flowdrive_pipeline.navsim.gpkg import map_gpkg_path, write_gpkg, write_map_root
from flowdrive_pipeline.navsim.map_api import MapAPI
from flowdrive_pipeline.navsim.maps import is_map_parquet_fresh, load_map
from flowdrive_pipeline.workspace import Workspace

from .conftest import build_tiny_map

LOCATION = "us-nv-las-vegas-strip"


def _install(workspace: Workspace, map_api: MapAPI) -> None:
    write_map_root(workspace.raw_maps, {LOCATION: "9.15.1915"})
    write_gpkg(map_gpkg_path(workspace.raw_maps, LOCATION), map_api, 32611, "9.15.1915")


def test_first_load_converts_to_parquet_with_everything(workspace: Workspace) -> None:
    original = build_tiny_map()
    _install(workspace, original)
    loaded = load_map(workspace, "las_vegas")
    assert workspace.map_parquet(LOCATION).is_file()
    assert loaded.name == LOCATION and loaded.meta["projectedCoordSystem"] == "epsg:32611"
    assert set(loaded.layers) == set(original.layers)
    for name, layer in original.layers.items():
        got = loaded.layer(name)
        assert got.fid.tolist() == layer.fid.tolist(), name
        assert all(shapely.equals_exact(got.geometry, layer.geometry, tolerance=0)), name
        assert list(got.attributes) == list(layer.attributes), name
    lanes = loaded.layer(m.LANES)
    assert lanes.column("lane_group_fid").dtype == np.int64
    assert np.isnan(lanes.column("speed_limit_mps")[1])
    assert loaded.layer(m.CROSSWALKS).column("creator_id").tolist() == [None]
    stops = loaded.layer(m.LANE_CONNECTORS).column("traffic_light_stop_line_fids")
    assert stops.tolist() == ["300,301", ""]
    assert len(loaded.layer(m.STOP_POLYGONS)) == 0
    # STRtree built lazily and queryable
    assert lanes.fid[lanes.query(shapely.Point(70, 2))].tolist() == [2]


def test_reload_is_cached_and_stale_parquet_is_rebuilt(workspace: Workspace) -> None:
    original = build_tiny_map()
    _install(workspace, original)
    first = load_map(workspace, LOCATION)
    assert load_map(workspace, LOCATION) is first
    # the GPKG changes: one intersection more
    layer = original.layers[m.INTERSECTIONS]
    original.layers[m.INTERSECTIONS] = type(layer)(
        layer.name, np.array([30, 31]), np.array([layer.geometry[0], shapely.box(0, 0, 1, 1)]),
        {"intersection_type_fid": np.array([1, 2])},
    )
    gpkg = map_gpkg_path(workspace.raw_maps, LOCATION)
    write_gpkg(gpkg, original, 32611, "9.15.1915")
    stat = gpkg.stat()
    os.utime(gpkg, ns=(stat.st_atime_ns, stat.st_mtime_ns + 10**9))
    assert not is_map_parquet_fresh(gpkg, workspace.map_parquet(LOCATION))
    assert load_map(workspace, LOCATION).layer(m.INTERSECTIONS).fid.tolist() == [30, 31]


def test_unknown_map_names_the_json(workspace: Workspace) -> None:
    _install(workspace, build_tiny_map())
    with pytest.raises(DataError, match="maps-v1.0.json: unknown map location .sg-one-north."):
        load_map(workspace, "sg-one-north")
