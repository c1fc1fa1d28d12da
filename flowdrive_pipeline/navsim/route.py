"""Route and lane-graph queries on a `MapAPI`, with nuPlan's column semantics (nuplan_maps.md).

    lane_ids = route_lane_ids(map_api, scene.current.roadblock_ids)  # lanes + connectors on route
    path = baseline_path(map_api, lane_ids[0])                        # centerline LineString
    red = lane_connector_ids_by_light(scene.current.traffic_lights, is_red=True)

OpenScene's `roadblock_ids` route holds roadblock (lane group) *and* roadblock-connector (lane
group connector) ids; lanes hang off roadblocks by `lane_group_fid`, connectors off roadblock
connectors by `lane_group_connector_fid`. Lane and connector ids are disjoint.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
import shapely

from flowdrive_pipeline.navsim import map_api as m
from flowdrive_pipeline.navsim.map_api import MapAPI

DEFAULT_SPEED_LIMIT_MPS = 15.0  # PDM-Closed's limit when a lane has none (navsim_v2_metrics §8)


def route_lane_ids(map_api: MapAPI, roadblock_ids: Iterable[int]) -> np.ndarray:
    """(M,) int64 ids: lanes whose roadblock, then connectors whose roadblock connector, is on
    the route (navsim: the route lane dict of PDM-Closed / DDC)."""
    route = np.fromiter((int(r) for r in roadblock_ids), dtype=np.int64)
    lanes = map_api.layer(m.LANES)
    connectors = map_api.layer(m.LANE_CONNECTORS)
    on_route_lanes = lanes.fid[np.isin(lanes.id_column("lane_group_fid"), route)]
    on_route_connectors = connectors.fid[
        np.isin(connectors.id_column("lane_group_connector_fid"), route)
    ]
    return np.concatenate([on_route_lanes, on_route_connectors]).astype(np.int64)


def is_lane_connector(map_api: MapAPI, fids: Sequence[int] | np.ndarray) -> np.ndarray:
    """(M,) bool: which ids are lane connectors (the rest are lanes)."""
    return np.isin(np.asarray(fids, dtype=np.int64), map_api.layer(m.LANE_CONNECTORS).fid)


def baseline_paths(map_api: MapAPI, fids: Sequence[int] | np.ndarray) -> np.ndarray:
    """(M,) centerline LineStrings of lanes or connectors (`baseline_paths` by lane_fid /
    lane_connector_fid). KeyError for an id without a baseline path."""
    layer = map_api.layer(m.BASELINE_PATHS)
    by_lane, by_connector = layer.row_of("lane_fid"), layer.row_of("lane_connector_fid")
    rows = []
    for fid in np.asarray(fids, dtype=np.int64).tolist():
        row = by_lane.get(fid, by_connector.get(fid))
        if row is None:
            raise KeyError(f"map {map_api.name}: no baseline path for lane or connector {fid}")
        rows.append(row)
    return layer.geometry[np.array(rows, dtype=np.int64)] if rows else np.array([], dtype=object)


def baseline_path(map_api: MapAPI, fid: int) -> shapely.LineString:
    """Centerline of one lane or lane connector."""
    return baseline_paths(map_api, [fid])[0]


def lane_polygons(map_api: MapAPI, fids: Sequence[int] | np.ndarray) -> np.ndarray:
    """(M,) polygons: `lanes_polygons` by fid, connectors from
    `gen_lane_connectors_scaled_width_polygons` by lane_connector_fid (None where absent)."""
    lanes = map_api.layer(m.LANES)
    connector_polygons = map_api.layer(m.LANE_CONNECTOR_POLYGONS)
    lane_rows = lanes.row_of("lane_fid") or {int(f): i for i, f in enumerate(lanes.fid)}
    connector_rows = connector_polygons.row_of("lane_connector_fid")
    out = np.empty(len(fids), dtype=object)
    for i, fid in enumerate(np.asarray(fids, dtype=np.int64).tolist()):
        if fid in lane_rows:
            out[i] = lanes.geometry[lane_rows[fid]]
        elif fid in connector_rows:
            out[i] = connector_polygons.geometry[connector_rows[fid]]
    return out


def speed_limits(map_api: MapAPI, fids: Sequence[int] | np.ndarray) -> np.ndarray:
    """(M,) `speed_limit_mps` of lanes / connectors; DEFAULT_SPEED_LIMIT_MPS where missing."""
    out = np.full(len(fids), DEFAULT_SPEED_LIMIT_MPS)
    fids = np.asarray(fids, dtype=np.int64)
    for layer in (map_api.layer(m.LANES), map_api.layer(m.LANE_CONNECTORS)):
        if "speed_limit_mps" not in layer.attributes or not len(layer):
            continue
        limits = np.asarray(layer.column("speed_limit_mps"), dtype=np.float64)  # (N,)
        hit = np.isin(fids, layer.fid)
        if hit.any():
            values = limits[layer.rows(fids[hit])]
            out[hit] = np.where(np.isnan(values), DEFAULT_SPEED_LIMIT_MPS, values)
    return out


def _group(keys: np.ndarray, values: np.ndarray) -> dict[int, tuple[int, ...]]:
    """key -> values with that key (map order), skipping missing (-1) keys."""
    out: dict[int, list[int]] = {}
    for key, value in zip(keys.tolist(), values.tolist(), strict=True):
        if key >= 0 and value >= 0:
            out.setdefault(key, []).append(value)
    return {k: tuple(v) for k, v in out.items()}


def _lane_successors(map_api: MapAPI) -> dict[int, tuple[int, ...]]:
    """Lane-graph edges: lane -> connectors leaving it (`exit_lane_fid`), connector -> the lane
    it enters (`entry_lane_fid`)."""
    connectors = map_api.layer(m.LANE_CONNECTORS)
    successors = _group(connectors.id_column("exit_lane_fid"), connectors.fid)
    successors.update(_group(connectors.fid, connectors.id_column("entry_lane_fid")))
    return successors


def _lane_predecessors(map_api: MapAPI) -> dict[int, tuple[int, ...]]:
    """Reverse edges of `lane_successors`."""
    connectors = map_api.layer(m.LANE_CONNECTORS)
    predecessors = _group(connectors.id_column("entry_lane_fid"), connectors.fid)
    predecessors.update(_group(connectors.fid, connectors.id_column("exit_lane_fid")))
    return predecessors


def _roadblock_successors(map_api: MapAPI) -> dict[int, tuple[int, ...]]:
    """Roadblock graph: roadblock -> roadblock connectors leaving it, connector -> roadblock."""
    links = map_api.layer(m.LANE_GROUP_CONNECTORS)
    successors = _group(links.id_column("from_lane_group_fid"), links.fid)
    successors.update(_group(links.fid, links.id_column("to_lane_group_fid")))
    return successors


def lane_connector_ids_by_light(
    traffic_lights: Iterable[tuple[int, bool]], is_red: bool = True
) -> np.ndarray:
    """(K,) int64 lane-connector ids whose light is red (or green with is_red=False)."""
    return np.array([int(c) for c, red in traffic_lights if bool(red) == is_red], dtype=np.int64)


def _connector_stop_lines(map_api: MapAPI) -> dict[int, tuple[int, ...]]:
    """connector -> stop polygon ids, from the comma-separated `traffic_light_stop_line_fids`."""
    connectors = map_api.layer(m.LANE_CONNECTORS)
    if "traffic_light_stop_line_fids" not in connectors.attributes:
        return {}
    out = {}
    for fid, text in zip(connectors.fid.tolist(), connectors.column("traffic_light_stop_line_fids"),
                         strict=True):
        ids = tuple(int(float(t)) for t in str(text or "").split(",") if t.strip().isdigit())
        if ids:
            out[fid] = ids
    return out


def lane_successors(map_api: MapAPI) -> dict[int, tuple[int, ...]]:
    """Lane-graph edges: lane -> connectors leaving it (`exit_lane_fid`), connector -> the lane
    it enters (`entry_lane_fid`). Built once per map; do not mutate."""
    return map_api.derived("lane_successors", _lane_successors)


def lane_predecessors(map_api: MapAPI) -> dict[int, tuple[int, ...]]:
    """Reverse edges of `lane_successors`. Built once per map; do not mutate."""
    return map_api.derived("lane_predecessors", _lane_predecessors)


def roadblock_successors(map_api: MapAPI) -> dict[int, tuple[int, ...]]:
    """Roadblock graph: roadblock -> roadblock connectors leaving it, connector -> roadblock."""
    return map_api.derived("roadblock_successors", _roadblock_successors)


def connector_stop_lines(map_api: MapAPI) -> dict[int, tuple[int, ...]]:
    """connector -> stop polygon ids, from the comma-separated `traffic_light_stop_line_fids`."""
    return map_api.derived("connector_stop_lines", _connector_stop_lines)


def _baseline_coordinates(map_api: MapAPI) -> dict[int, np.ndarray]:
    layer = map_api.layer(m.BASELINE_PATHS)
    out: dict[int, np.ndarray] = {}
    for column in ("lane_fid", "lane_connector_fid"):
        for fid, row in layer.row_of(column).items():
            out[fid] = shapely.get_coordinates(layer.geometry[row])
    return out


def baseline_coordinates(map_api: MapAPI) -> dict[int, np.ndarray]:
    """lane / connector id -> (P, 2) vertices of its baseline path, for every baseline of the
    map. Built once per map; do not mutate."""
    return map_api.derived("baseline_coordinates", _baseline_coordinates)
