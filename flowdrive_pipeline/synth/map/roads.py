"""Procedural towns: a grid of signalised junctions whose corners are curved roads.

    network = build_network("us-ma-boston")      # deterministic per location
    map_api = network.map_api                     # nuPlan layers (synth/map/layers.py)

A town is an `nx × ny` grid of junctions `spacing` m apart. The four corner junctions are
replaced by curved roads joining their two neighbours, so every junction is a 4-way (inside) or
a T (on the edge) and no lane dead-ends: vehicles can drive forever. Every road is two-way with
`LANES_PER_DIRECTION` lanes of `LANE_WIDTH` m per direction (right-hand traffic), a parking
strip and a sidewalk on each side. Arms of a junction are axis-aligned; roads stop at the
junction box (`JUNCTION_HALF` m from its centre), then a crosswalk and a stop line lie on the
last `STOP_SETBACK` m of every incoming lane.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flowdrive_pipeline.geometry import normalize_angle
from flowdrive_pipeline.synth.map.polyline import (
    Polyline,
    offset,
    quintic_curve,
    resample,
    straight,
)

LANE_WIDTH = 3.5
LANES_PER_DIRECTION = 2
PARKING_WIDTH = 2.5
SIDEWALK_WIDTH = 3.0
JUNCTION_HALF = 15.0  # roads end this far from the junction centre
CROSSWALK_DEPTH = 4.0  # crosswalk on the last metres of the road before the junction
STOP_SETBACK = 5.0  # stop line this far before the lane end (crosswalk + 1 m stop polygon)
CURVE_STUB = 22.0  # straight road kept next to each junction on curved roads
SPEED_LIMIT = 13.4  # m/s (30 mph)
TURN_SPEED_LIMIT = 8.0
ROAD_HALF = LANES_PER_DIRECTION * LANE_WIDTH  # 7 m: divider to kerb
KERB_HALF = ROAD_HALF + PARKING_WIDTH  # 9.5 m: divider to sidewalk

# Town layouts per nuPlan location: (nx, ny, spacing m). All four must exist (nuplan_maps.md).
LAYOUTS: dict[str, tuple[int, int, float]] = {
    "sg-one-north": (3, 3, 210.0),
    "us-ma-boston": (4, 3, 170.0),
    "us-nv-las-vegas-strip": (4, 4, 150.0),
    "us-pa-pittsburgh-hazelwood": (3, 4, 180.0),
}
MAP_VERSION = "synthetic-1.0"  # marks the maps as ours in nuplan-maps-v1.0.json
# Arms: 0 east, 1 north, 2 west, 3 south (direction from the junction centre).
ARM_VECTORS = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])


@dataclass
class Segment:
    """A lane or a lane connector: what vehicles drive along."""

    fid: int
    is_connector: bool
    line: Polyline
    group: int  # roadblock (lane group) or roadblock-connector fid
    speed_limit: float
    lane_index: int  # 0 = inner (next to the divider)
    successors: list[int] = field(default_factory=list)
    predecessors: list[int] = field(default_factory=list)
    left: int | None = None  # neighbouring lane of the same direction
    right: int | None = None
    junction: int = -1  # lanes: junction at their end; connectors: their junction
    arm: int = -1  # the approach arm (into `junction`)
    stop_s: float = float("nan")  # lanes: station of the stop line
    turn: str = ""  # connectors: straight / left / right
    polygon: object = None  # shapely Polygon


@dataclass
class Road:
    """Two-way road between junction arms; `centre` runs from junction a to junction b."""

    a: int
    arm_a: int
    b: int
    arm_b: int
    centre: np.ndarray  # (M, 2) divider line, resampled


@dataclass
class Junction:
    index: int
    centre: np.ndarray  # (2,)
    arms: list[int]  # arm directions with a road
    incoming: dict[int, list[int]] = field(default_factory=dict)  # arm -> incoming lane fids
    outgoing: dict[int, list[int]] = field(default_factory=dict)  # arm -> outgoing lane fids
    fid: int = -1  # intersection polygon fid


@dataclass
class RoadNetwork:
    location: str
    junctions: list[Junction]
    roads: list[Road]
    segments: dict[int, Segment] = field(default_factory=dict)
    roadblock_lanes: dict[int, list[int]] = field(default_factory=dict)  # roadblock -> lanes
    sidewalks: list[Polyline] = field(default_factory=list)  # pedestrian walking lines
    crosswalk_lines: list[tuple[int, int, Polyline]] = field(default_factory=list)  # (j, arm, line)
    parking_lines: list[Polyline] = field(default_factory=list)  # parking-strip centres
    parking_lot: np.ndarray | None = None  # (4,) minx, miny, maxx, maxy of the carpark lot
    map_api: object = None  # MapAPI, filled by town.build_network (layers.build_layers)
    conflicts: dict[int, set[int]] = field(default_factory=dict)  # connector -> crossing ones

    @property
    def lanes(self) -> list[Segment]:
        return [s for s in self.segments.values() if not s.is_connector]

    @property
    def connectors(self) -> list[Segment]:
        return [s for s in self.segments.values() if s.is_connector]


def grid_layout(nx: int, ny: int, spacing: float) -> tuple[list[Junction], list[Road]]:
    """Junctions of an nx × ny grid without its corners; straight roads between grid
    neighbours and one curved road per removed corner."""
    corners = {(0, 0), (nx - 1, 0), (0, ny - 1), (nx - 1, ny - 1)}
    cells = [(i, j) for j in range(ny) for i in range(nx) if (i, j) not in corners]
    index = {c: k for k, c in enumerate(cells)}
    junctions = [
        Junction(k, np.array([i * spacing, j * spacing]), []) for k, (i, j) in enumerate(cells)
    ]
    roads: list[Road] = []

    def connect(c0: tuple[int, int], arm0: int, c1: tuple[int, int], arm1: int) -> None:
        j0, j1 = junctions[index[c0]], junctions[index[c1]]
        j0.arms.append(arm0)
        j1.arms.append(arm1)
        roads.append(
            Road(j0.index, arm0, j1.index, arm1, road_centre(j0.centre, arm0, j1.centre, arm1))
        )

    for i, j in cells:
        if (i + 1, j) in index:
            connect((i, j), 0, (i + 1, j), 2)
        if (i, j + 1) in index:
            connect((i, j), 1, (i, j + 1), 3)
    # each removed corner: join its horizontal neighbour (arm towards the corner) and vertical one
    for ci, cj in sorted(corners):
        hx = (1 if ci == 0 else nx - 2, cj)
        vy = (ci, 1 if cj == 0 else ny - 2)
        connect(hx, 2 if ci == 0 else 0, vy, 3 if cj == 0 else 1)
    for junction in junctions:
        junction.arms.sort()
    return junctions, roads


def road_centre(c0: np.ndarray, arm0: int, c1: np.ndarray, arm1: int) -> np.ndarray:
    """(M, 2) divider from junction box edge to box edge; curved roads get a quintic middle."""
    p0 = c0 + JUNCTION_HALF * ARM_VECTORS[arm0]
    p1 = c1 + JUNCTION_HALF * ARM_VECTORS[arm1]
    if (arm0 - arm1) % 4 == 2:  # opposite arms: a straight road
        return straight(p0, p1)
    q0 = p0 + CURVE_STUB * ARM_VECTORS[arm0]
    q1 = p1 + CURVE_STUB * ARM_VECTORS[arm1]
    h0 = arm0 * np.pi / 2.0
    h1 = arm1 * np.pi / 2.0 + np.pi  # arriving into junction 1
    curve = quintic_curve(q0, h0, q1, h1)
    return resample(np.concatenate([straight(p0, q0)[:-1], curve[:-1], straight(q1, p1)]))


class FidAllocator:
    """Integer ids, unique across every layer of a map (lanes and connectors disjoint)."""

    def __init__(self) -> None:
        self.next = 1000

    def __call__(self) -> int:
        self.next += 1
        return self.next


def add_lanes(network: RoadNetwork, ids: FidAllocator) -> None:
    """Per road and direction: a roadblock of parallel lanes ending at both junction boxes."""
    for road in network.roads:
        for forward in (True, False):
            path = road.centre if forward else road.centre[::-1]
            start, end = (road.a, road.b) if forward else (road.b, road.a)
            arm_end = road.arm_b if forward else road.arm_a
            arm_start = road.arm_a if forward else road.arm_b
            group = ids()
            fids = [ids() for _ in range(LANES_PER_DIRECTION)]
            network.roadblock_lanes[group] = fids
            for k, fid in enumerate(fids):
                line = Polyline(offset(path, -(k + 0.5) * LANE_WIDTH))
                lane = Segment(
                    fid,
                    False,
                    line,
                    group,
                    SPEED_LIMIT,
                    k,
                    junction=end,
                    arm=arm_end,
                    stop_s=line.length - STOP_SETBACK,
                )
                lane.left = fids[k - 1] if k > 0 else None
                lane.right = fids[k + 1] if k + 1 < len(fids) else None
                network.segments[fid] = lane
            network.junctions[end].incoming[arm_end] = fids
            network.junctions[start].outgoing[arm_start] = fids
            network.parking_lines.append(Polyline(offset(path, -(ROAD_HALF + PARKING_WIDTH / 2))))
            network.sidewalks.append(Polyline(offset(path, -(KERB_HALF + SIDEWALK_WIDTH / 2))))


def turn_of(arm_in: int, arm_out: int) -> str:
    """straight / left / right / uturn for entering from `arm_in` and leaving by `arm_out`."""
    heading_in = arm_in * np.pi / 2.0 + np.pi
    delta = float(normalize_angle(arm_out * np.pi / 2.0 - heading_in))
    return {0: "straight", 1: "left", -1: "right"}.get(round(delta / (np.pi / 2.0)), "uturn")


def add_connectors(network: RoadNetwork, ids: FidAllocator) -> dict[tuple[int, int], list[int]]:
    """Lane connectors per junction: straight lane k -> k, left from the inner lane, right from
    the outer lane. Returns (incoming roadblock, outgoing roadblock) -> connector fids."""
    groups: dict[tuple[int, int], list[int]] = {}
    for junction in network.junctions:
        for arm_in, in_lanes in junction.incoming.items():
            for arm_out, out_lanes in junction.outgoing.items():
                turn = turn_of(arm_in, arm_out)
                if turn == "uturn":
                    continue
                ks = {"straight": range(len(in_lanes)), "left": [0], "right": [len(in_lanes) - 1]}[
                    turn
                ]
                key = (network.segments[in_lanes[0]].group, network.segments[out_lanes[0]].group)
                for k in ks:
                    src, dst = network.segments[in_lanes[k]], network.segments[out_lanes[k]]
                    p0, p1 = src.line.pose_at(src.line.length), dst.line.pose_at(0.0)
                    if turn == "straight":
                        points = straight(p0[:2], p1[:2])
                    else:
                        points = resample(quintic_curve(p0[:2], p0[2], p1[:2], p1[2]))
                    limit = SPEED_LIMIT if turn == "straight" else TURN_SPEED_LIMIT
                    conn = Segment(
                        ids(),
                        True,
                        Polyline(points),
                        -1,
                        limit,
                        k,
                        junction=junction.index,
                        arm=arm_in,
                        turn=turn,
                    )
                    conn.successors, conn.predecessors = [dst.fid], [src.fid]
                    src.successors.append(conn.fid)
                    dst.predecessors.append(conn.fid)
                    network.segments[conn.fid] = conn
                    groups.setdefault(key, []).append(conn.fid)
    for fids in groups.values():
        group = ids()
        for fid in fids:
            network.segments[fid].group = group
    return groups


def connector_conflicts(network: RoadNetwork) -> dict[int, set[int]]:
    """Connectors of one junction whose paths cross or merge (polygons overlap), excluding
    pairs from the same lane (those queue behind each other instead)."""
    out: dict[int, set[int]] = {c.fid: set() for c in network.connectors}
    by_junction: dict[int, list[Segment]] = {}
    for c in network.connectors:
        by_junction.setdefault(c.junction, []).append(c)
    for conns in by_junction.values():
        shrunk = [c.polygon.buffer(-0.3) for c in conns]
        for a in range(len(conns)):
            for b in range(a + 1, len(conns)):
                if conns[a].predecessors == conns[b].predecessors:
                    continue
                if shrunk[a].intersects(shrunk[b]):
                    out[conns[a].fid].add(conns[b].fid)
                    out[conns[b].fid].add(conns[a].fid)
    return out
