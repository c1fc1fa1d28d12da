"""Route lanes and PDM-Closed's route centreline from a nuPlan MapAPI.

navsim `metric_cache_processor.py::_load_route_dicts` (on-route lanes = interior lanes of the
route roadblocks and lane connectors of the route roadblock connectors) and
`abstract_pdm_planner.py::_get_starting_lane` / `_get_discrete_centerline` (a lane-graph search
from the starting lane over the route, search depth 30 roadblocks, baseline paths concatenated).
The map queries (route lanes, baselines, the lane graph) are navsim/route.py's; this module adds
PDM-Closed's search on them.
"""

from __future__ import annotations

import numpy as np
import shapely

from flowdrive_pipeline.geometry import ego_corners, normalize_angle, rear_axle_to_center
from flowdrive_pipeline.navsim.map_api import MapAPI
from flowdrive_pipeline.navsim.route import baseline_coordinates, lane_polygons, lane_successors
from flowdrive_pipeline.navsim.route import route_lane_ids as shared_route_lane_ids

SEARCH_DEPTH = 30  # roadblocks (abstract_pdm_planner.py)


def route_lane_ids(map_api: MapAPI, roadblock_ids: tuple[int, ...]) -> np.ndarray:
    """(R,) sorted lane + lane-connector ids whose roadblock / roadblock connector is on the
    route (navsim/route.py's, in the metric cache's sorted order)."""
    return np.asarray(
        sorted(int(i) for i in shared_route_lane_ids(map_api, roadblock_ids)), np.int64
    )


def _baselines(map_api: MapAPI) -> dict[int, np.ndarray]:
    """lane / connector id -> (P, 2) baseline vertices (navsim/route.py, built once per map)."""
    return baseline_coordinates(map_api)


def _baseline_lengths(map_api: MapAPI) -> dict[int, float]:
    def build(api: MapAPI) -> dict[int, float]:
        return {
            i: float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())
            for i, p in _baselines(api).items()
        }

    return map_api.derived("metric_cache.route.baseline_lengths", build)


def _successors(map_api: MapAPI, on_route: set[int]) -> dict[int, list[int]]:
    """Lane graph restricted to the route: lane -> its connectors -> their entry lanes."""
    successors = lane_successors(map_api)
    return {i: [s for s in successors.get(i, ()) if s in on_route] for i in on_route}


def _heading_error(points: np.ndarray, pose: np.ndarray) -> float:
    """|heading of the baseline at its vertex nearest the rear axle - ego heading|; a vertex's
    heading is that of the segment leaving it (the last vertex: the segment reaching it)."""
    i = int(np.argmin(np.linalg.norm(points - pose[:2], axis=1)))
    j = min(i, len(points) - 2)
    heading = np.arctan2(*(points[j + 1] - points[j])[::-1])
    return abs(float(normalize_angle(heading - pose[2])))


def starting_lane(map_api: MapAPI, lane_ids: np.ndarray, pose: np.ndarray) -> int | None:
    """navsim abstract_pdm_planner.py::_get_starting_lane for the rear-axle pose (3,).

    1. The on-route lanes / connectors whose polygon intersects the rear-axle point, the one
       with the smallest heading error (`_get_intersecting_lanes`; no tolerance).
    2. Else the first on-route lane whose polygon contains the ego's box centre, else the one
       whose polygon is nearest the ego footprint.
    navsim breaks ties by its occupancy map's query order (1) and its route-dict order (2);
    here ids are tried in ascending order, which only matters for exact ties.
    """
    baselines = _baselines(map_api)
    ids = np.asarray(lane_ids, np.int64)
    polygons = dict(zip(ids.tolist(), lane_polygons(map_api, ids), strict=True))
    lanes = [i for i, g in polygons.items() if g is not None and len(baselines.get(i, ())) > 1]
    rear_axle = shapely.Point(pose[:2])
    hit = [i for i in lanes if polygons[i].intersects(rear_axle)]
    if hit:
        return min(hit, key=lambda i: _heading_error(baselines[i], pose))
    centre = shapely.Point(rear_axle_to_center(np.asarray(pose, np.float64))[:2])
    footprint = shapely.Polygon(ego_corners(np.asarray(pose, np.float64)))
    best, best_distance = None, np.inf
    for lane in lanes:
        if polygons[lane].contains(centre):
            return lane
        distance = polygons[lane].distance(footprint)
        if distance < best_distance:
            best, best_distance = lane, distance
    return best


def route_lane_sequence(map_api: MapAPI, lane_ids: np.ndarray, pose: np.ndarray) -> list[int]:
    """The lanes / connectors of the centreline, in driving order: the longest successor chain
    over on-route lanes from the starting lane (depth-limited). Empty without a start."""
    baselines = _baselines(map_api)
    start = starting_lane(map_api, lane_ids, pose)
    if start is None:
        return []
    graph = _successors(map_api, {int(i) for i in lane_ids})
    length = _baseline_lengths(map_api)
    # longest chain by label correction: best[n] = longest route length reaching n from start
    best = {start: length.get(start, 0.0)}
    parent: dict[int, int] = {}
    depth = {start: 1}
    queue = [start]
    while queue:
        node = queue.pop()
        if depth[node] >= 2 * SEARCH_DEPTH:
            continue
        for nxt in graph.get(node, []):
            total = best[node] + length.get(nxt, 0.0)
            if nxt in baselines and total > best.get(nxt, -1.0) and nxt != start:
                best[nxt], parent[nxt], depth[nxt] = total, node, depth[node] + 1
                queue.append(nxt)
    node = max(best, key=lambda n: best[n])
    best_path = [node]
    while best_path[-1] in parent and len(best_path) < 4 * SEARCH_DEPTH:
        best_path.append(parent[best_path[-1]])
    best_path.reverse()
    return best_path


def discrete_centerline(map_api: MapAPI, lanes: list[int]) -> np.ndarray:
    """(P, 3) PDM-Closed's discrete centreline: every lane's baseline vertices concatenated
    (shared end points kept twice), each vertex with the heading to its successor and the last
    one repeating it (abstract_pdm_planner.py::_get_discrete_centerline over nuplan
    `extract_discrete_polyline` / `compute_linestring_heading`)."""
    baselines = _baselines(map_api)
    parts = []
    for lane in lanes:
        pts = baselines[lane]
        step = np.diff(pts, axis=0)
        heading = np.arctan2(step.T[1], step.T[0])
        parts.append(np.column_stack([pts, np.append(heading, heading[-1])]))
    return np.concatenate(parts)


def route_centerline(
    map_api: MapAPI, lane_ids: np.ndarray, pose: np.ndarray, lanes: list[int] | None = None
) -> np.ndarray:
    """(P, 2) centreline of `route_lane_sequence` (or of `lanes`, when already known),
    repeated vertices dropped (projections and distances are the same as on navsim's path
    with its repeated vertices)."""
    lanes = route_lane_sequence(map_api, lane_ids, pose) if lanes is None else lanes
    if not lanes:
        return np.stack([pose[:2], pose[:2] + 1.0 * np.array([np.cos(pose[2]), np.sin(pose[2])])])
    points = discrete_centerline(map_api, lanes)[:, :2]
    keep = np.ones(len(points), bool)
    keep[1:] = np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-6
    return points[keep]
