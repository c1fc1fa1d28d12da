from __future__ import annotations

import sqlite3
import struct
from pathlib import Path

import numpy as np
import pytest
import shapely

from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.navsim import map_api as m
from flowdrive_pipeline.navsim.gpkg import (
    map_gpkg_path,
    read_gpkg,
    write_gpkg,
    write_map_root,
)
from flowdrive_pipeline.navsim.gpkg_geometry import decode_geometries
from flowdrive_pipeline.navsim.map_api import MapAPI, MapLayer


def _equal(a: np.ndarray, b: np.ndarray) -> bool:
    if a.dtype.kind == "f":
        return bool(np.array_equal(a, b, equal_nan=True))
    return a.tolist() == b.tolist()


def test_round_trip_keeps_every_layer_id_attribute_and_geometry(
    tmp_path: Path, tiny_map: MapAPI
) -> None:
    path = tmp_path / "map.gpkg"
    write_gpkg(path, tiny_map, epsg=32611, version="9.15.1915")
    back = read_gpkg(path)
    assert back.name == "us-nv-las-vegas-strip"
    assert set(back.layers) == set(m.MAP_LAYERS)
    for name, layer in tiny_map.layers.items():
        got = back.layer(name)
        assert got.fid.tolist() == layer.fid.tolist(), name
        assert got.fid.dtype == np.int64
        assert all(shapely.equals_exact(got.geometry, layer.geometry, tolerance=0)), name
        assert set(got.attributes) == set(layer.attributes), name
        for col, values in layer.attributes.items():
            assert _equal(got.column(col), values), (name, col)
    assert back.layer(m.LANES).column("lane_group_fid").dtype == np.int64
    # an id column with NULLs comes back as float with NaN
    lane_fid = back.layer(m.BASELINE_PATHS).column("lane_fid")
    assert np.isnan(lane_fid[3]) and lane_fid[0] == 1.0
    assert back.layer(m.LANE_CONNECTORS).column("traffic_light_stop_line_fids").tolist() == [
        "300,301",
        "",
    ]
    assert len(back.layer(m.STOP_POLYGONS)) == 0


def test_file_carries_crs_meta_and_gpkg_registry(tmp_path: Path, tiny_map: MapAPI) -> None:
    path = tmp_path / "map.gpkg"
    write_gpkg(path, tiny_map, epsg=32611, version="1.0")
    db = sqlite3.connect(path)
    meta = dict(db.execute("SELECT key, value FROM meta"))
    assert meta["projectedCoordSystem"] == "epsg:32611" and meta["version"] == "1.0"
    geom_cols = {r[0]: (r[2], r[3]) for r in db.execute("SELECT * FROM gpkg_geometry_columns")}
    assert geom_cols[m.STOP_POLYGONS] == ("POLYGON", 32611)
    assert geom_cols[m.BASELINE_PATHS] == ("LINESTRING", 32611)
    wkt = db.execute("SELECT definition FROM gpkg_spatial_ref_sys WHERE srs_id = 32611").fetchone()[
        0
    ]
    assert 'PARAMETER["central_meridian",-117]' in wkt
    kinds = dict(db.execute("SELECT table_name, data_type FROM gpkg_contents"))
    assert kinds["meta"] == "attributes" and kinds[m.LANES] == "features"
    assert db.execute("PRAGMA application_id").fetchone()[0] == 0x47504B47
    assert back_meta(path)["location"] == "us-nv-las-vegas-strip"


def back_meta(path: Path) -> dict[str, str]:
    return read_gpkg(path).meta


def test_decodes_foreign_headers_and_empty_geometry() -> None:
    wkb = shapely.to_wkb(shapely.Point(1, 2), byte_order=0)  # big-endian WKB
    xyz_env = b"GP\x00" + bytes([0b0100]) + struct.pack(">i", 4326) + struct.pack(">6d", *range(6))
    empty = b"GP\x00" + bytes([0b10001]) + struct.pack("<i", 0) + shapely.to_wkb(shapely.Polygon())
    geoms = decode_geometries([xyz_env + wkb, empty, None], Path("x.gpkg"), "layer")
    assert geoms[0].equals(shapely.Point(1, 2))
    assert geoms[1].is_empty and geoms[2] is None
    with pytest.raises(DataError, match="not GeoPackage binary"):
        decode_geometries([b"XX" + wkb], Path("x.gpkg"), "layer")


def test_wgs84_layers_are_projected_to_utm(tmp_path: Path) -> None:
    """A real-style map: layers in EPSG:4326, meta names the UTM zone."""
    path = tmp_path / "map.gpkg"
    layer = MapLayer(m.INTERSECTIONS, np.array([7]), np.array([shapely.Point(-74.0060, 40.7128)]))
    write_gpkg(path, MapAPI("x", {m.INTERSECTIONS: layer}), epsg=4326, version="1")
    db = sqlite3.connect(path)
    db.execute("UPDATE meta SET value = 'epsg:32618' WHERE key = 'projectedCoordSystem'")
    db.commit()
    db.close()
    point = read_gpkg(path).layer(m.INTERSECTIONS).geometry[0]
    # reference value from Snyder's (USGS) transverse Mercator series
    assert point.x == pytest.approx(583959.372, abs=0.01)
    assert point.y == pytest.approx(4507350.998, abs=0.01)


def test_map_root_resolves_versions_and_aliases(tmp_path: Path) -> None:
    write_map_root(tmp_path, {"us-nv-las-vegas-strip": "9.15.1915", "sg-one-north": "9.17.1964"})
    assert (
        map_gpkg_path(tmp_path, "las_vegas")
        == tmp_path / "us-nv-las-vegas-strip/9.15.1915/map.gpkg"
    )
    with pytest.raises(DataError, match="unknown map location 'us-ma-boston'"):
        map_gpkg_path(tmp_path, "us-ma-boston")
    with pytest.raises(DataError, match="not found"):
        map_gpkg_path(tmp_path / "nowhere", "sg-one-north")


def test_missing_or_garbage_file_is_data_error(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="not found"):
        read_gpkg(tmp_path / "missing.gpkg")
    (tmp_path / "bad.gpkg").write_bytes(b"not sqlite at all" * 100)
    with pytest.raises(DataError, match="bad.gpkg"):
        read_gpkg(tmp_path / "bad.gpkg")


def test_wgs84_map_stays_wgs84_when_meta_says_so(tmp_path: Path) -> None:
    path = tmp_path / "map.gpkg"
    layer = MapLayer(m.INTERSECTIONS, np.array([7]), np.array([shapely.Point(-74.0, 40.7)]))
    write_gpkg(path, MapAPI("x", {m.INTERSECTIONS: layer}), epsg=4326, version="1")
    assert read_gpkg(path).layer(m.INTERSECTIONS).geometry[0].equals(shapely.Point(-74.0, 40.7))
