"""A map prepared for the synthetic sensors: flat ground polygons by material, in paint order.

`build_render_map` runs once per map. It turns the nuPlan layers (reference nuplan_maps.md) into
polygons on the ground plane z = 0: walkways, car parks, the drivable surface (roadblocks,
roadblock connectors, intersections), kerbs along its outline, crosswalk stripes and lane
markings. The camera paints them in layer order (later layers on top); the LiDAR looks up the
material under each ground return. Long lines are cut into short pieces so that a frame only
touches the geometry near the car.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from functools import cached_property

import cv2
import numpy as np
import shapely
import shapely.ops

from flowdrive_pipeline.navsim import map_api as layers
from flowdrive_pipeline.navsim.map_api import MapAPI

MARKING_WIDTH = 0.15  # m, US lane lines are 4-6 in
DASH_LENGTH, DASH_PERIOD = 3.0, 12.0  # m, MUTCD broken line: 10 ft dash, 30 ft gap (rounded)
KERB_WIDTH = 0.3  # m
STRIPE_WIDTH = 0.5  # m, zebra bars and gaps
PIECE_LENGTH = 20.0  # m, long lines are cut into pieces of at most this length
PROBE_OFFSET = 0.8  # m, side probes that decide what kind of line a boundary is
SIMPLIFY_TOLERANCE = 0.02  # m


class Material(IntEnum):
    """Ground materials (also the LiDAR's ground intensity classes)."""

    OFFROAD = 0
    WALKWAY = 1
    CARPARK = 2
    ROAD = 3
    KERB = 4
    CROSSWALK = 5
    LANE_DASH = 6
    EDGE_LINE = 7
    CENTER_LINE = 8


@dataclass
class GroundLayer:
    """Polygons of one material on z = 0, global frame."""

    material: Material
    polygons: np.ndarray  # (P,) shapely Polygons

    @cached_property
    def tree(self) -> shapely.STRtree:
        return shapely.STRtree(self.polygons)

    def near(self, region: shapely.Geometry) -> np.ndarray:
        """The polygons (K,) that intersect `region`."""
        if len(self.polygons) == 0:
            return self.polygons
        return self.polygons[np.sort(self.tree.query(region, predicate="intersects"))]


@dataclass
class RenderMap:
    """All ground layers of one map in paint order (later on top)."""

    name: str
    layers: tuple[GroundLayer, ...]


def polygon_parts(geometries: np.ndarray) -> np.ndarray:
    """Non-empty Polygon parts (P,) of any geometries (multi-polygons are split)."""
    geometries = np.asarray(geometries, dtype=object)
    if len(geometries) == 0:
        return np.array([], dtype=object)
    # make_valid may return collections holding multi-polygons: split twice.
    parts = shapely.get_parts(shapely.get_parts(shapely.make_valid(geometries)))
    keep = (shapely.get_type_id(parts) == 3) & ~shapely.is_empty(parts)
    parts = parts[keep]
    return parts[shapely.area(parts) > 1e-6]


def line_parts(geometries: np.ndarray) -> np.ndarray:
    """Non-empty LineString parts (L,) of any line geometries (polygons give their rings)."""
    geometries = np.asarray(geometries, dtype=object)
    if len(geometries) == 0:
        return np.array([], dtype=object)
    parts = shapely.get_parts(geometries)
    is_polygon = shapely.get_type_id(parts) == 3
    lines = parts[np.isin(shapely.get_type_id(parts), (1, 2)) & ~shapely.is_empty(parts)]
    if is_polygon.any():  # rings as plain LineStrings
        coords, ring = shapely.get_coordinates(shapely.get_rings(parts[is_polygon]),
                                               return_index=True)
        lines = np.concatenate([lines, shapely.linestrings(coords, indices=ring)])
    return lines[shapely.length(lines) > 1e-3]


def cut_lines(lines: np.ndarray, piece_length: float = PIECE_LENGTH) -> np.ndarray:
    """Lines (L,) cut into consecutive pieces (Q,) of at most `piece_length` metres."""
    if len(lines) == 0:
        return lines
    lengths = shapely.length(lines)  # (L,)
    counts = np.maximum(np.ceil(lengths / piece_length).astype(np.int64), 1)
    owner = np.repeat(np.arange(len(lines)), counts)  # (Q,)
    index = np.arange(len(owner)) - np.repeat(np.cumsum(counts) - counts, counts)
    step = lengths[owner] / counts[owner]
    return np.array([shapely.ops.substring(lines[o], i * s, (i + 1) * s)
                     for o, i, s in zip(owner, index, step, strict=True)], dtype=object)


def line_strips(lines: np.ndarray, width: float) -> np.ndarray:
    """Painted strips (Q,) of `width` along lines, cut into short pieces."""
    pieces = cut_lines(lines)
    if len(pieces) == 0:
        return pieces
    return polygon_parts(shapely.buffer(pieces, width / 2.0, cap_style="flat", join_style="mitre"))


def kerb_strips(outline: np.ndarray) -> np.ndarray:
    """Kerb strips (Q,) KERB_WIDTH wide just outside the drivable outline (road on its left)."""
    pieces = cut_lines(outline)
    if len(pieces) == 0:
        return pieces
    # A negative single-sided buffer grows to the right of the line, away from the road.
    return polygon_parts(shapely.buffer(pieces, -KERB_WIDTH, single_sided=True,
                                        cap_style="flat", join_style="mitre"))


def dashed_strips(lines: np.ndarray, width: float = MARKING_WIDTH) -> np.ndarray:
    """Broken-line dashes (D,) along lines: DASH_LENGTH on, DASH_PERIOD apart."""
    if len(lines) == 0:
        return lines
    lengths = shapely.length(lines)  # (L,)
    counts = np.floor(np.maximum(lengths - DASH_LENGTH, 0.0) / DASH_PERIOD).astype(np.int64) + 1
    owner = np.repeat(np.arange(len(lines)), counts)  # (D,)
    index = np.arange(len(owner)) - np.repeat(np.cumsum(counts) - counts, counts)
    start = index * DASH_PERIOD
    end = np.minimum(start + DASH_LENGTH, lengths[owner])
    a = shapely.get_coordinates(shapely.line_interpolate_point(lines[owner], start))  # (D, 2)
    b = shapely.get_coordinates(shapely.line_interpolate_point(lines[owner], end))  # (D, 2)
    dashes = shapely.linestrings(np.stack([a, b], 1))  # (D,) straight 2-point dashes
    return polygon_parts(shapely.buffer(dashes, width / 2.0, cap_style="flat"))


def zebra_stripes(crosswalks: np.ndarray) -> np.ndarray:
    """Zebra bars (S,) inside each crosswalk, parallel to its short side (the traffic)."""
    stripes = []
    for crosswalk in crosswalks:
        rect = np.asarray(shapely.minimum_rotated_rectangle(crosswalk).exterior.coords)[:4]
        edges = np.diff(np.vstack([rect, rect[:1]]), axis=0)  # (4, 2)
        k = int(np.argmax(np.linalg.norm(edges, axis=1)))
        along = edges[k] / np.linalg.norm(edges[k])  # walking direction, the long side
        across = np.array([-along[1], along[0]])
        s = (rect - rect[k]) @ along
        t = (rect - rect[k]) @ across
        starts = np.arange(s.min() + STRIPE_WIDTH / 2, s.max() - STRIPE_WIDTH / 2, 2 * STRIPE_WIDTH)
        corners = np.stack([  # (B, 4, 2) bar corners in (s, t)
            np.stack([starts, np.full_like(starts, t.min())], -1),
            np.stack([starts + STRIPE_WIDTH, np.full_like(starts, t.min())], -1),
            np.stack([starts + STRIPE_WIDTH, np.full_like(starts, t.max())], -1),
            np.stack([starts, np.full_like(starts, t.max())], -1),
        ], 1)
        world = rect[k] + corners[..., :1] * along + corners[..., 1:] * across  # (B, 4, 2)
        stripes.append(shapely.intersection(shapely.polygons(world), crosswalk))
    return polygon_parts(np.concatenate(stripes)) if stripes else np.array([], dtype=object)


def classify_boundaries(boundaries: np.ndarray, map_api: MapAPI) -> dict[Material, np.ndarray]:
    """Split lane boundaries into dashed dividers, solid edge lines and centre lines.

    Probes PROBE_OFFSET either side of each boundary's midpoint: both in the same roadblock ->
    a lane divider (dashed); in two different roadblocks -> the line between opposing
    roadblocks (yellow); otherwise the road edge (solid white, also beside a car park strip).
    Boundaries whose midpoint is inside an intersection are not painted (connector boundaries).
    """
    if len(boundaries) == 0:
        return {}
    mid = shapely.line_interpolate_point(boundaries, 0.5, normalized=True)
    ahead = shapely.line_interpolate_point(boundaries, np.minimum(
        shapely.line_locate_point(boundaries, mid) + 0.1, shapely.length(boundaries)))
    behind = shapely.line_interpolate_point(boundaries, np.maximum(
        shapely.line_locate_point(boundaries, mid) - 0.1, 0.0))
    tangent = shapely.get_coordinates(ahead) - shapely.get_coordinates(behind)  # (L, 2)
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-9)
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], 1)
    centre = shapely.get_coordinates(mid)  # (L, 2)
    left, right = centre + PROBE_OFFSET * normal, centre - PROBE_OFFSET * normal
    group_left = _containing_row(map_api, layers.LANE_GROUPS, left)
    group_right = _containing_row(map_api, layers.LANE_GROUPS, right)
    in_junction = _containing_row(map_api, layers.INTERSECTIONS, centre) >= 0
    both_in_roadblocks = (group_left >= 0) & (group_right >= 0)
    divider = both_in_roadblocks & (group_left == group_right)
    centre_line = both_in_roadblocks & (group_left != group_right)
    edge = ~both_in_roadblocks  # beside a kerb, a car park or a junction mouth
    paint = ~in_junction
    return {
        Material.LANE_DASH: boundaries[divider & paint],
        Material.CENTER_LINE: boundaries[centre_line & paint],
        Material.EDGE_LINE: boundaries[edge & paint],
    }


def _containing_row(map_api: MapAPI, name: str, points: np.ndarray) -> np.ndarray:
    """Row (K,) of the first polygon of layer `name` containing each point, -1 for none."""
    layer = map_api.layer(name)
    out = np.full(len(points), -1, dtype=np.int64)
    if len(layer) == 0 or len(points) == 0:
        return out
    point_idx, rows = layer.query(shapely.points(points), predicate="within")
    out[point_idx[::-1]] = rows[::-1]  # the first match wins
    return out


def build_render_map(map_api: MapAPI) -> RenderMap:
    """Prepare the ground layers of `map_api` for the camera and LiDAR (once per map)."""
    road = polygon_parts(np.concatenate([
        map_api.layer(layers.LANE_GROUPS).geometry,
        map_api.layer(layers.LANE_GROUP_CONNECTORS).geometry,
        map_api.layer(layers.INTERSECTIONS).geometry,
    ]))
    carpark = polygon_parts(map_api.layer(layers.CARPARK_AREAS).geometry)
    walkway = polygon_parts(map_api.layer(layers.WALKWAYS).geometry)
    crosswalk = polygon_parts(map_api.layer(layers.CROSSWALKS).geometry)
    surface = np.concatenate([road, carpark])
    # Close hairline gaps between neighbouring polygons so the outline has no inner slivers.
    drivable = (shapely.union_all(shapely.buffer(surface, 0.05)).buffer(-0.05)
                if len(surface) else shapely.Polygon())
    # Oriented outline (exterior counter-clockwise, holes clockwise): the road is on its left.
    kerb_lines = (line_parts(np.array([shapely.orient_polygons(drivable)], dtype=object))
                  if len(surface) else surface)
    boundaries = line_parts(map_api.layer(layers.BOUNDARIES).geometry)
    kinds = classify_boundaries(boundaries, map_api)
    empty = np.array([], dtype=object)
    markings = (
        (Material.LANE_DASH, dashed_strips(kinds.get(Material.LANE_DASH, empty))),
        (Material.EDGE_LINE, line_strips(kinds.get(Material.EDGE_LINE, empty), MARKING_WIDTH)),
        (Material.CENTER_LINE, line_strips(kinds.get(Material.CENTER_LINE, empty),
                                           2 * MARKING_WIDTH)),
    )
    if len(crosswalk):  # lane lines stop at crosswalks
        zebra_area = shapely.union_all(crosswalk)
        markings = tuple((m, polygon_parts(shapely.difference(p, zebra_area)) if len(p) else p)
                         for m, p in markings)
    ordered = (
        (Material.WALKWAY, walkway),
        (Material.CARPARK, carpark),
        (Material.ROAD, road),
        (Material.KERB, kerb_strips(kerb_lines)),
        (Material.CROSSWALK, zebra_stripes(crosswalk)),
        *markings,
    )
    # Densely sampled map polygons (0.5 m vertices) cost per vertex in every frame; 2 cm
    # simplification keeps their shape to well under a pixel.
    return RenderMap(map_api.name, tuple(
        GroundLayer(m, polygon_parts(shapely.simplify(p, SIMPLIFY_TOLERANCE)) if len(p) else p)
        for m, p in ordered))


def polygon_rings(polygons: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Open rings of polygons: vertices (V, 2), ring start offsets (R + 1,), ring -> polygon (R,).

    Ring r is `vertices[starts[r]:starts[r + 1]]`; the closing duplicate vertex is dropped.
    """
    if len(polygons) == 0:
        return np.zeros((0, 2)), np.zeros(1, np.int64), np.zeros(0, np.int64)
    rings, ring_polygon = shapely.get_rings(polygons, return_index=True)
    coords, ring_of_vertex = shapely.get_coordinates(rings, return_index=True)
    counts = np.bincount(ring_of_vertex, minlength=len(rings))  # (R,) incl. closing vertex
    last = np.cumsum(counts) - 1
    keep = np.ones(len(coords), bool)
    keep[last] = False
    starts = np.concatenate([[0], np.cumsum(counts - 1)])
    return coords[keep], starts, ring_polygon


def polygon_ring_ranges(ring_polygon: np.ndarray) -> np.ndarray:
    """(P, 2) [first, last) ring of each polygon, from the sorted ring -> polygon index (R,)."""
    if len(ring_polygon) == 0:
        return np.zeros((0, 2), np.int64)
    cuts = np.flatnonzero(np.diff(ring_polygon)) + 1
    return np.stack([np.concatenate([[0], cuts]), np.concatenate([cuts, [len(ring_polygon)]])], 1)


def rasterize_materials(render_map: RenderMap, centre: np.ndarray, half_extent: float,
                        resolution: float) -> np.ndarray:
    """(S, S) uint8 Material grid around global `centre` (2,), axis-aligned with the map.

    Cell (row, col) covers x = centre_x - half_extent + (col + 0.5) * resolution and y likewise
    with row. Unpainted cells are OFFROAD.
    """
    size = int(np.ceil(2 * half_extent / resolution))
    grid = np.zeros((size, size), np.uint8)
    region = shapely.box(*(centre - half_extent), *(centre + half_extent))
    shift = 2  # sub-pixel vertex precision for cv2.fillPoly
    for layer in render_map.layers:
        vertices, starts, ring_polygon = polygon_rings(layer.near(region))
        # cv2 puts integer coordinates at pixel centres, hence the half-cell shift.
        pixels = np.round(((vertices - (centre - half_extent)) / resolution - 0.5) * (1 << shift))
        pixels = pixels.astype(np.int32)
        for first, last in polygon_ring_ranges(ring_polygon):
            rings = [pixels[starts[r]:starts[r + 1]] for r in range(first, last)]
            cv2.fillPoly(grid, rings, int(layer.material), shift=shift)
    return grid
