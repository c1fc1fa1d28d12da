"""WGS 84 longitude/latitude -> WGS 84 / UTM (EPSG 326zz / 327zz), without pyproj.

Krüger's series to 4th order in n (Karney 2011, "Transverse Mercator with an accuracy of a few
nanometers"; the form on Wikipedia's "Universal Transverse Mercator coordinate system"), accurate
to well under a millimetre inside a zone. Used only to bring real nuPlan layers stored in WGS 84
into the projected frame named by the map's `projectedCoordSystem`.
"""

from __future__ import annotations

import numpy as np

_A = 6378137.0  # WGS 84 semi-major axis (m)
_F = 1.0 / 298.257223563  # WGS 84 flattening
_K0 = 0.9996  # UTM scale on the central meridian
_N = _F / (2.0 - _F)
_RECTIFYING_RADIUS = _A / (1.0 + _N) * (1.0 + _N**2 / 4.0 + _N**4 / 64.0)
_ALPHA = np.array([
    _N / 2.0 - 2.0 * _N**2 / 3.0 + 5.0 * _N**3 / 16.0 + 41.0 * _N**4 / 180.0,
    13.0 * _N**2 / 48.0 - 3.0 * _N**3 / 5.0 + 557.0 * _N**4 / 1440.0,
    61.0 * _N**3 / 240.0 - 103.0 * _N**4 / 140.0,
    49561.0 * _N**4 / 161280.0,
])
_ECC = 2.0 * np.sqrt(_N) / (1.0 + _N)  # first eccentricity


def wgs84_to_utm(lonlat: np.ndarray, epsg: int) -> np.ndarray:
    """(N, 2) longitude, latitude in degrees -> (N, 2) easting, northing in metres."""
    zone, hemisphere = epsg % 100, epsg // 100
    if hemisphere not in (326, 327) or not 1 <= zone <= 60:
        raise ValueError(f"EPSG:{epsg} is not a WGS 84 / UTM zone")
    lon = np.radians(lonlat[:, 0] - (zone * 6 - 183))
    lat = np.radians(lonlat[:, 1])
    sin_lat = np.sin(lat)
    t = np.sinh(np.arctanh(sin_lat) - _ECC * np.arctanh(_ECC * sin_lat))
    xi = np.arctan2(t, np.cos(lon))  # (N,)
    eta = np.arctanh(np.sin(lon) / np.sqrt(1.0 + t**2))  # (N,)
    j2 = 2.0 * np.arange(1, 5)[:, None]  # (4, 1)
    easting = eta + (_ALPHA[:, None] * np.cos(j2 * xi) * np.sinh(j2 * eta)).sum(0)
    northing = xi + (_ALPHA[:, None] * np.sin(j2 * xi) * np.cosh(j2 * eta)).sum(0)
    false_northing = 0.0 if hemisphere == 326 else 10_000_000.0
    return np.stack([
        500_000.0 + _K0 * _RECTIFYING_RADIUS * easting,
        false_northing + _K0 * _RECTIFYING_RADIUS * northing,
    ], -1)
