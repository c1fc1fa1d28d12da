"""In-memory nuPlan map: one `MapLayer` per GPKG layer, each with an STRtree built on load.

This is the contract between the map reader (`navsim/maps.py`: GPKG -> parquet -> MapAPI) and the
stages that query maps (cache BEV rasters, fields, metrics). Layer and column names are
nuplan-devkit's (reference nuplan_maps.md); ids are the integer GPKG `fid`s.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
import shapely

# nuPlan GPKG layer names used by this project.
LANES = "lanes_polygons"
LANE_GROUPS = "lane_groups_polygons"  # roadblocks
LANE_CONNECTORS = "lane_connectors"
LANE_CONNECTOR_POLYGONS = "gen_lane_connectors_scaled_width_polygons"
LANE_GROUP_CONNECTORS = "lane_group_connectors"  # roadblock connectors
BASELINE_PATHS = "baseline_paths"
BOUNDARIES = "boundaries"
INTERSECTIONS = "intersections"
STOP_POLYGONS = "stop_polygons"
CROSSWALKS = "crosswalks"
WALKWAYS = "walkways"
CARPARK_AREAS = "carpark_areas"
MAP_LAYERS: tuple[str, ...] = (
    LANES,
    LANE_GROUPS,
    LANE_CONNECTORS,
    LANE_CONNECTOR_POLYGONS,
    LANE_GROUP_CONNECTORS,
    BASELINE_PATHS,
    BOUNDARIES,
    INTERSECTIONS,
    STOP_POLYGONS,
    CROSSWALKS,
    WALKWAYS,
    CARPARK_AREAS,
)


def _as_ids(values: np.ndarray | None, n: int) -> np.ndarray:
    if values is None:
        return np.full(n, -1, np.int64)
    values = np.asarray(values)
    if values.dtype.kind in "iu":
        return values.astype(np.int64)
    if values.dtype.kind == "f":
        return np.where(np.isnan(values), -1, values).astype(np.int64)
    out = np.full(n, -1, np.int64)
    for i, v in enumerate(values):
        if v is not None and v == v and str(v).strip() != "":
            out[i] = int(float(v))
    return out


@dataclass
class MapLayer:
    """One layer: parallel arrays of ids, shapely geometries and attribute columns."""

    name: str
    fid: np.ndarray  # (N,) int64
    geometry: np.ndarray  # (N,) shapely geometries, map frame
    attributes: dict[str, np.ndarray] = field(default_factory=dict)  # column -> (N,)

    def __len__(self) -> int:
        return len(self.fid)

    @cached_property
    def tree(self) -> shapely.STRtree:
        return shapely.STRtree(self.geometry)

    @cached_property
    def _row_of_fid(self) -> dict[int, int]:
        return {int(f): i for i, f in enumerate(self.fid)}

    def rows(self, fids: np.ndarray | list[int]) -> np.ndarray:
        """Row indices of the given ids (KeyError for an unknown id)."""
        return np.array([self._row_of_fid[int(f)] for f in fids], dtype=np.int64)

    def query(
        self, geometry: shapely.Geometry | np.ndarray, predicate: str | None = "intersects"
    ) -> np.ndarray:
        """Rows whose geometry satisfies `predicate` with `geometry` (STRtree query)."""
        return self.tree.query(geometry, predicate=predicate)

    def column(self, name: str) -> np.ndarray:
        return self.attributes[name]

    def id_column(self, name: str) -> np.ndarray:
        """(N,) int64 of an id-valued column, -1 where missing (NULL/NaN/empty) or absent.

        Ids may be stored as int, as float with NaN (nullable columns) or as text (some
        real GPKGs); consumers compare ids as integers (reference nuplan_maps.md "Ids").
        """
        cache = self.__dict__.setdefault("_id_columns", {})
        if name not in cache:
            cache[name] = _as_ids(self.attributes.get(name), len(self))
        return cache[name]

    def row_of(self, name: str) -> dict[int, int]:
        """id value of column `name` -> row (first row wins), e.g. baseline_paths.lane_fid."""
        cache = self.__dict__.setdefault("_row_of", {})
        if name not in cache:
            ids = self.id_column(name)
            cache[name] = {int(v): i for i, v in reversed(list(enumerate(ids))) if v >= 0}
        return cache[name]

    @classmethod
    def empty(cls, name: str) -> MapLayer:
        return cls(name, np.zeros(0, np.int64), np.array([], dtype=object))


@dataclass
class MapAPI:
    """All layers of one map (a nuPlan location)."""

    name: str
    layers: dict[str, MapLayer]
    meta: dict[str, str] = field(default_factory=dict)  # the GPKG `meta` table (key -> value)

    def derived(self, key: str, build: Callable[[MapAPI], Any]) -> Any:
        """`build(self)` computed once per map and cached on it (lane graphs, lookups).

        The cached value is shared: callers must not mutate it.
        """
        cache = self.__dict__.setdefault("_derived", {})
        if key not in cache:
            cache[key] = build(self)
        return cache[key]

    def layer(self, name: str) -> MapLayer:
        """The layer, or an empty one when the map does not have it."""
        layer = self.layers.get(name)  # not `or`: an empty layer is falsy (__len__ == 0)
        return layer if layer is not None else MapLayer.empty(name)
