"""GeoPackage pieces below the table level: SRS definitions and the binary geometry encoding.

The encoding is OGC GeoPackage 1.2 §2.1.3: "GP", version 0, a flags byte (bit 0 byte order,
bits 1-3 envelope contents, bit 4 empty geometry, bit 5 extended type), the srs_id, an optional
envelope, then ISO WKB.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import shapely

from flowdrive_pipeline.errors import DataError

# GP header envelope sizes by the flags' envelope-contents indicator (GeoPackage §2.1.3.1.1).
_ENVELOPE_BYTES = {0: 0, 1: 32, 2: 48, 3: 48, 4: 64}
_WGS84_GEOGCS = (
    'GEOGCS["WGS 84",DATUM["WGS_1984",SPHEROID["WGS 84",6378137,298.257223563,'
    'AUTHORITY["EPSG","7030"]],AUTHORITY["EPSG","6326"]],PRIMEM["Greenwich",0,'
    'AUTHORITY["EPSG","8901"]],UNIT["degree",0.0174532925199433,AUTHORITY["EPSG","9122"]],'
    'AXIS["Latitude",NORTH],AXIS["Longitude",EAST],AUTHORITY["EPSG","4326"]]'
)


def srs_wkt(epsg: int) -> tuple[str, str]:
    """(name, WKT1 definition) of EPSG:4326 or a WGS 84 / UTM zone (EPSG 326zz north, 327zz south).

    Real nuPlan maps use UTM zones only (32648, 32619, 32611, 32617); without pyproj we spell
    those definitions out instead of looking up arbitrary codes.
    """
    if epsg == 4326:
        return "WGS 84", _WGS84_GEOGCS
    zone, hemisphere = epsg % 100, epsg // 100
    if hemisphere not in (326, 327) or not 1 <= zone <= 60:
        raise ValueError(f"EPSG:{epsg} is not WGS 84 or a WGS 84 / UTM zone")
    north = hemisphere == 326
    name = f"WGS 84 / UTM zone {zone}{'N' if north else 'S'}"
    geogcs = _WGS84_GEOGCS.replace('AXIS["Latitude",NORTH],AXIS["Longitude",EAST],', "")
    wkt = (
        f'PROJCS["{name}",{geogcs},PROJECTION["Transverse_Mercator"],'
        f'PARAMETER["latitude_of_origin",0],PARAMETER["central_meridian",{zone * 6 - 183}],'
        f'PARAMETER["scale_factor",0.9996],PARAMETER["false_easting",500000],'
        f'PARAMETER["false_northing",{0 if north else 10000000}],'
        f'UNIT["metre",1,AUTHORITY["EPSG","9001"]],AXIS["Easting",EAST],AXIS["Northing",NORTH],'
        f'AUTHORITY["EPSG","{epsg}"]]'
    )
    return name, wkt


# ---------------------------------------------------------------------------------------------
# GeoPackage binary geometry
# ---------------------------------------------------------------------------------------------
def encode_geometries(geometries: np.ndarray, srs_id: int) -> list[bytes | None]:
    """GP header (magic, version 0, flags, srs_id, xy envelope) + little-endian WKB per geometry."""
    wkb = shapely.to_wkb(geometries, byte_order=1, flavor="iso")  # (N,) bytes, ISO WKB (spec)
    bounds = shapely.bounds(geometries)  # (N, 4) minx, miny, maxx, maxy; NaN when empty
    empty = shapely.is_empty(geometries)
    out: list[bytes | None] = []
    for geom_wkb, (minx, miny, maxx, maxy), is_empty in zip(wkb, bounds, empty, strict=True):
        if geom_wkb is None:
            out.append(None)
        elif is_empty:  # flags: little endian, no envelope, empty bit (bit 4)
            out.append(b"GP\x00" + bytes([0b10001]) + struct.pack("<i", srs_id) + geom_wkb)
        else:  # flags: little endian, envelope [minx, maxx, miny, maxy]
            header = (
                b"GP\x00" + bytes([0b00011]) + struct.pack("<i4d", srs_id, minx, maxx, miny, maxy)
            )
            out.append(header + geom_wkb)
    return out


def decode_geometries(blobs: list[bytes | None], path: Path, layer: str) -> np.ndarray:
    """GeoPackage binary blobs -> (N,) shapely geometries (None for NULL)."""
    wkbs: list[bytes | None] = []
    for blob in blobs:
        if blob is None:
            wkbs.append(None)
            continue
        blob = bytes(blob)
        if len(blob) < 8 or blob[:2] != b"GP":
            raise DataError(path, f"layer {layer}: geometry is not GeoPackage binary")
        flags = blob[3]
        if flags & 0b100000:
            raise DataError(path, f"layer {layer}: extended GeoPackage geometry is not supported")
        envelope = _ENVELOPE_BYTES.get((flags >> 1) & 0b111)
        if envelope is None:
            raise DataError(path, f"layer {layer}: invalid GeoPackage envelope flags {flags:#x}")
        wkbs.append(blob[8 + envelope :])
    try:
        return shapely.from_wkb(np.array(wkbs, dtype=object))
    except shapely.errors.GEOSException as exc:
        raise DataError(path, f"layer {layer}: malformed WKB ({exc})") from exc
