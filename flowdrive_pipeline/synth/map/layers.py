"""A `RoadNetwork` as nuPlan GPKG layers (columns per reference nuplan_maps.md).

Drivable area for DAC is the union of roadblocks (`lane_groups_polygons`), intersections and
carparks (navsim `PDMDrivableMap`), so every junction gets an intersection polygon covering all
its connectors and each parking strip is a carpark area.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import shapely

from flowdrive_pipeline.navsim import map_api as layers
from flowdrive_pipeline.navsim.map_api import MapAPI, MapLayer
from flowdrive_pipeline.synth.map import roads as R
from flowdrive_pipeline.synth.map.polyline import Polyline, offset, resample

if TYPE_CHECKING:
    from flowdrive_pipeline.synth.map.roads import FidAllocator, Junction, RoadNetwork

STOP_LINE_TRAFFIC_LIGHT = 2  # nuPlan StopLineType.TRAFFIC_LIGHT
# EPSG of the real nuPlan maps (nuplan_maps.md "The meta table").
LOCATION_EPSG = {
    "sg-one-north": 32648,
    "us-ma-boston": 32619,
    "us-nv-las-vegas-strip": 32611,
    "us-pa-pittsburgh-hazelwood": 32617,
}


class _LayerBuilder:
    """Rows of one layer: fid, geometry and attribute values, appended one at a time."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.fids: list[int] = []
        self.geoms: list[object] = []
        self.attrs: dict[str, list[object]] = {}

    def add(self, fid: int, geom: object, **attrs: object) -> None:
        self.fids.append(fid)
        self.geoms.append(geom)
        for key, value in attrs.items():
            self.attrs.setdefault(key, []).append(value)

    def build(self) -> MapLayer:
        geoms = np.empty(len(self.geoms), dtype=object)
        geoms[:] = self.geoms
        attrs = {k: _column(v) for k, v in self.attrs.items()}
        return MapLayer(self.name, np.array(self.fids, dtype=np.int64), geoms, attrs)


def _column(values: list[object]) -> np.ndarray:
    if all(isinstance(v, int) for v in values):
        return np.array(values, dtype=np.int64)
    if all(isinstance(v, int | float) or v is None for v in values):
        return np.array([np.nan if v is None else float(v) for v in values], dtype=np.float64)
    out = np.empty(len(values), dtype=object)
    out[:] = values
    return out


def strip_polygon(path: np.ndarray, left: float, right: float) -> shapely.Polygon:
    """Polygon between the offsets `left` > `right` (m, left positive) of a path."""
    return shapely.Polygon(np.concatenate([offset(path, left), offset(path, right)[::-1]]))


def junction_polygon(junction: Junction, half: float, kerb: float) -> shapely.Geometry:
    """Central square plus one rectangle per arm out to `half` (+0.5 m overlap with roads)."""
    cx, cy = junction.centre
    parts = [shapely.box(cx - kerb, cy - kerb, cx + kerb, cy + kerb)]
    reach = half + 0.5
    for arm in junction.arms:
        x0, x1, y0, y1 = {
            0: (0, reach, -kerb, kerb),
            1: (-kerb, kerb, 0, reach),
            2: (-reach, 0, -kerb, kerb),
            3: (-kerb, kerb, -reach, 0),
        }[arm]
        parts.append(shapely.box(cx + x0, cy + y0, cx + x1, cy + y1))
    return shapely.union_all(parts).normalize()


def build_layers(
    network: RoadNetwork, groups: dict[tuple[int, int], list[int]], ids: FidAllocator
) -> MapAPI:
    """Every GPKG layer of the network (sets lane / connector polygons on its segments)."""
    b = {name: _LayerBuilder(name) for name in layers.MAP_LAYERS}
    stop_fid: dict[int, int] = {}  # incoming lane -> stop polygon
    for junction in network.junctions:
        _add_junction(network, junction, b, ids)
    for group, lane_fids in network.roadblock_lanes.items():
        _add_roadblock(network, group, lane_fids, b, stop_fid, ids)
    b[layers.CARPARK_AREAS].add(ids(), shapely.box(*network.parking_lot))
    _add_connector_layers(network, groups, b, stop_fid, ids)
    return MapAPI(
        network.location, {name: lb.build() for name, lb in b.items()}, {"synthetic": "true"}
    )


def _add_junction(
    network: RoadNetwork, junction: Junction, b: dict[str, _LayerBuilder], ids: FidAllocator
) -> None:
    """Intersection polygon, sidewalk corner plazas and one crosswalk per arm."""
    junction.fid = ids()
    b[layers.INTERSECTIONS].add(
        junction.fid, junction_polygon(junction, R.JUNCTION_HALF, R.KERB_HALF)
    )
    c = junction.centre
    lo, hi = R.KERB_HALF, R.JUNCTION_HALF + 0.5
    for sx in (-1, 1):  # sidewalk corner plazas between the arms
        for sy in (-1, 1):
            xs = sorted([c[0] + sx * lo, c[0] + sx * hi])
            ys = sorted([c[1] + sy * lo, c[1] + sy * hi])
            b[layers.WALKWAYS].add(ids(), shapely.box(xs[0], ys[0], xs[1], ys[1]))
    for arm in junction.arms:  # crosswalk across the whole arm, just outside the box
        b[layers.CROSSWALKS].add(
            ids(),
            arm_box(c, arm, R.JUNCTION_HALF, R.JUNCTION_HALF + R.CROSSWALK_DEPTH, R.KERB_HALF),
        )
        u = R.ARM_VECTORS[arm]
        mid, across = c + u * (R.JUNCTION_HALF + R.CROSSWALK_DEPTH / 2), np.array([-u[1], u[0]])
        reach = R.KERB_HALF + 0.5  # from just inside one sidewalk to the other
        line = Polyline(resample(np.stack([mid - reach * across, mid + reach * across])))
        network.crosswalk_lines.append((junction.index, arm, line))


def _add_roadblock(
    network: RoadNetwork,
    group: int,
    lane_fids: list[int],
    b: dict[str, _LayerBuilder],
    stop_fid: dict[int, int],
    ids: FidAllocator,
) -> None:
    """Roadblock polygon, boundaries, lanes with baselines and stop lines, parking strip and
    sidewalk of one road direction."""
    first = network.segments[lane_fids[0]]
    # travel-direction divider line = the inner lane shifted left by half a lane
    path = offset(first.line.points, 0.5 * R.LANE_WIDTH)
    b[layers.LANE_GROUPS].add(group, strip_polygon(path, 0.0, -R.ROAD_HALF))
    boundary_ids = []
    for k in range(len(lane_fids) + 1):
        fid = ids()
        boundary_ids.append(fid)
        b[layers.BOUNDARIES].add(
            fid,
            shapely.LineString(offset(path, -k * R.LANE_WIDTH)),
            boundary_type_fid=0 if k in (0, len(lane_fids)) else 1,
        )
    for k, fid in enumerate(lane_fids):
        lane = network.segments[fid]
        lane.polygon = strip_polygon(path, -k * R.LANE_WIDTH, -(k + 1) * R.LANE_WIDTH)
        b[layers.LANES].add(
            fid,
            lane.polygon,
            lane_fid=fid,
            lane_group_fid=group,
            lane_index=k,
            speed_limit_mps=lane.speed_limit,
            left_boundary_fid=boundary_ids[k],
            right_boundary_fid=boundary_ids[k + 1],
        )
        b[layers.BASELINE_PATHS].add(
            ids(), shapely.LineString(lane.line.points), lane_fid=fid, lane_connector_fid=None
        )
        stop = lane.line.pose_at([lane.stop_s, lane.stop_s + 1.0])[:, :2]
        stop_fid[fid] = ids()
        b[layers.STOP_POLYGONS].add(
            stop_fid[fid],
            shapely.buffer(shapely.LineString(stop), R.LANE_WIDTH / 2, cap_style="flat"),
            stop_polygon_type_fid=STOP_LINE_TRAFFIC_LIGHT,
        )
    b[layers.CARPARK_AREAS].add(ids(), strip_polygon(path, -R.ROAD_HALF, -R.KERB_HALF))
    b[layers.WALKWAYS].add(
        ids(), strip_polygon(path, -R.KERB_HALF, -R.KERB_HALF - R.SIDEWALK_WIDTH)
    )


def arm_box(
    centre: np.ndarray, arm: int, near: float, far: float, half_width: float
) -> shapely.Polygon:
    """Axis-aligned box along a junction arm between distances `near` and `far` from the centre."""
    u = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])[arm]
    n = np.array([-u[1], u[0]])
    corners = [
        centre + u * d + n * w
        for d, w in ((near, -half_width), (far, -half_width), (far, half_width), (near, half_width))
    ]
    return shapely.Polygon(corners).normalize()


def _add_connector_layers(
    network: RoadNetwork,
    groups: dict[tuple[int, int], list[int]],
    b: dict[str, _LayerBuilder],
    stop_fid: dict[int, int],
    ids: FidAllocator,
) -> None:
    for (from_group, to_group), conn_fids in groups.items():
        polygons = []
        junction = -1
        for fid in conn_fids:
            conn = network.segments[fid]
            junction = conn.junction
            pts = conn.line.points
            left, right = ids(), ids()
            b[layers.BOUNDARIES].add(
                left, shapely.LineString(offset(pts, R.LANE_WIDTH / 2)), boundary_type_fid=2
            )
            b[layers.BOUNDARIES].add(
                right, shapely.LineString(offset(pts, -R.LANE_WIDTH / 2)), boundary_type_fid=2
            )
            conn.polygon = strip_polygon(pts, R.LANE_WIDTH / 2, -R.LANE_WIDTH / 2)
            polygons.append(conn.polygon)
            src = conn.predecessors[0]
            b[layers.LANE_CONNECTORS].add(
                fid,
                shapely.LineString(pts),
                exit_lane_fid=src,
                entry_lane_fid=conn.successors[0],
                lane_group_connector_fid=conn.group,
                speed_limit_mps=conn.speed_limit,
                traffic_light_stop_line_fids=str(stop_fid[src]),
            )
            b[layers.LANE_CONNECTOR_POLYGONS].add(
                ids(),
                conn.polygon,
                lane_connector_fid=fid,
                left_boundary_fid=left,
                right_boundary_fid=right,
            )
            b[layers.BASELINE_PATHS].add(
                ids(), shapely.LineString(pts), lane_fid=None, lane_connector_fid=fid
            )
        group = network.segments[conn_fids[0]].group
        b[layers.LANE_GROUP_CONNECTORS].add(
            group,
            shapely.union_all(polygons),
            from_lane_group_fid=from_group,
            to_lane_group_fid=to_group,
            intersection_fid=network.junctions[junction].fid,
        )
