"""Flow-field benchmark: our vectorised U_risk / U_lane vs a naive per-cell Python loop.

A hand-built scene (a 3-lane route chain with a parallel off-route lane, 40 agents) on the
default 64x64 grid at 1 m. The naive version evaluates eq. 2 and eq. 3 cell by cell with
scalar shapely calls, as one would write it straight from the paper.

    .venv/bin/python benchmarks/fields.py [--scenes 40] [--naive-scenes 2]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import shapely

from flowdrive_pipeline.fields.potentials import RouteCenterlines
from flowdrive_pipeline.fields.scene_fields import FieldParams, route_centerlines, scene_fields
from flowdrive_pipeline.navsim import map_api as m
from flowdrive_pipeline.navsim.map_api import MapAPI, MapLayer
from flowdrive_pipeline.navsim.scene import Annotations, EgoStatus, Frame, Scene


def _layer(name: str, fids: list[int], geoms: list, **cols: list) -> MapLayer:
    return MapLayer(name, np.array(fids, np.int64), np.array(geoms, dtype=object),
                    {k: np.array(v, dtype=float) for k, v in cols.items()})


def bench_world(rng: np.random.Generator) -> tuple[Scene, MapAPI]:
    nan = float("nan")
    xs = np.linspace(0, 60, 121)
    l1 = shapely.LineString(np.stack([xs, 0.02 * xs**1.5], -1))
    c1 = shapely.LineString([l1.coords[-1], (70, 12)])
    l2 = shapely.LineString([(70, 12), (140, 30)])
    off = shapely.LineString([(0, -15), (140, -15)])
    map_api = MapAPI("us-ma-boston", {
        m.LANES: _layer(m.LANES, [1, 2, 3], [g.buffer(2) for g in (l1, l2, off)],
                        lane_group_fid=[10, 11, 12]),
        m.LANE_CONNECTORS: _layer(m.LANE_CONNECTORS, [100], [c1], exit_lane_fid=[1],
                                  entry_lane_fid=[2], lane_group_connector_fid=[20]),
        m.BASELINE_PATHS: _layer(m.BASELINE_PATHS, [1, 2, 3, 4], [l1, l2, off, c1],
                                 lane_fid=[1, 2, 3, nan], lane_connector_fid=[nan, nan, nan, 100]),
    })
    boxes = np.zeros((40, 7))
    boxes[:, :2] = rng.uniform(-30, 30, (40, 2))
    names = tuple(rng.choice(["vehicle", "pedestrian", "traffic_cone"], 40))
    ann = Annotations(boxes, names, np.zeros((40, 3)), tuple(map(str, range(40))))
    ego = EgoStatus(np.array([40.0, 3.0, 0.1]), np.zeros(2), np.zeros(2), np.eye(4)[1])
    frame = Frame("t", 0, "log", "s", "us-ma-boston", (10, 20, 11), (), ego, ann, None)
    return Scene("t", "log", "us-ma-boston", "trainval", (frame,) * 4, num_history=4), map_api


def naive_fields(scene: Scene, route: RouteCenterlines, p: FieldParams) -> np.ndarray:
    """Eq. 2 and 3 cell by cell: Python loops over cells, agents and centerlines."""
    h, w = p.grid.shape
    out = np.zeros((2, h, w))
    agents = [b[:2] for b, n in zip(scene.current.annotations.boxes,
                                    scene.current.annotations.names, strict=True) if n != "ego"]
    path = route.reference
    for i in range(h):
        for j in range(w):
            x = p.grid.x_min + (i + 0.5) * p.grid.resolution
            y = p.grid.y_min + (j + 0.5) * p.grid.resolution
            out[0, i, j] = sum(p.eta * math.exp(-((x - ax) ** 2 + (y - ay) ** 2)
                                                / (2 * p.sigma_m**2)) for ax, ay in agents)
            point = shapely.Point(x, y)
            d = min(line.distance(point) for line in route.lines)
            # L - s: the route left after the point's projection on the local stretch, plus
            # the route beyond that stretch (scene_fields.local_reference)
            remaining = path.length + route.beyond - path.project(point)
            out[1, i, j] = 0.5 * p.k_lat * d**2 + p.k_lon * remaining
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=40)
    parser.add_argument("--naive-scenes", type=int, default=2)
    args = parser.parse_args()
    scene, map_api = bench_world(np.random.default_rng(0))
    params = FieldParams()
    t0 = time.perf_counter()
    for _ in range(args.scenes):
        ours = scene_fields(scene, map_api, params)
    ours_rate = args.scenes / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    for _ in range(args.naive_scenes):
        naive = naive_fields(scene, route_centerlines(scene, map_api), params)
    naive_rate = args.naive_scenes / (time.perf_counter() - t0)
    np.testing.assert_allclose(ours["u_risk_raw"], naive[0], rtol=1e-4)
    np.testing.assert_allclose(ours["u_lane_raw"], naive[1], rtol=1e-4)
    print(f"grid {params.grid.shape}, 40 agents, 3 route centerlines + 1 off-route (results agree)")
    print(f"{'':14s}{'ours':>12s}{'naive loop':>14s}{'ratio':>9s}")
    print(f"{'scenes/s':14s}{ours_rate:12.1f}{naive_rate:14.2f}{ours_rate / naive_rate:8.0f}x")


if __name__ == "__main__":
    main()
