"""Synthetic sensors: ms per camera frame and per LiDAR sweep, vectorised vs a per-pixel loop.

    .venv/bin/python benchmarks/render.py [--boxes 30] [--repeats 5]

The baseline ray-casts each pixel (or LiDAR ray) in a Python loop: slab test against every
box, then the ground plane and the top-most map layer under the hit (shapely point-in-polygon).
Both run on the same small image / sweep, so the ratio compares like with like; our renderer is
also timed at the synth default 640×360 and the full 32×1024 sweep.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np
import shapely

from flowdrive_pipeline.navsim import map_api as layers
from flowdrive_pipeline.navsim.map_api import MapAPI, MapLayer
from flowdrive_pipeline.synth.sensors.camera import (
    CLASS_COLORS,
    GROUND_COLORS,
    build_render_map,
    render_camera,
    world_to_camera,
)
from flowdrive_pipeline.synth.sensors.lidar import beam_directions, cast_lidar, lidar_to_world
from flowdrive_pipeline.synth.sensors.render_map import RenderMap
from flowdrive_pipeline.synth.sensors.rigs import CameraRig, default_camera_rigs

SMALL = (80, 45)  # baseline image size
SMALL_SWEEP = (8, 256)  # baseline beams × azimuth steps


def crossing_map() -> MapAPI:
    """A 4-way crossing of two 4-lane roads with sidewalks and crosswalks."""
    def layer(name: str, geometries: list[shapely.Geometry], first: int) -> MapLayer:
        return MapLayer(name, np.arange(first, first + len(geometries)),
                        np.array(geometries, dtype=object))
    groups, bounds, walks, zebras = [], [], [], []
    for axis in (0, 1):
        for lo, hi in ((-200.0, -10.0), (10.0, 200.0)):
            for side in (-1.0, 1.0):
                box = (lo, min(0, 7 * side), hi, max(0, 7 * side))
                swapped = (box[1], box[0], box[3], box[2])
                groups.append(shapely.box(*box) if axis == 0 else shapely.box(*swapped))
            for y in (-7.0, -3.5, 0.0, 3.5, 7.0):
                pts = [(lo, y), (hi, y)] if axis == 0 else [(y, lo), (y, hi)]
                bounds.append(shapely.LineString(pts))
            for y0, y1 in ((7.3, 10.0), (-10.0, -7.3)):
                walks.append(shapely.box(lo, y0, hi, y1) if axis == 0 else
                             shapely.box(y0, lo, y1, hi))
            edge = 10.0 if lo > 0 else -14.0
            zebras.append(shapely.box(edge, -7, edge + 4, 7) if axis == 0 else
                          shapely.box(-7, edge, 7, edge + 4))
    return MapAPI("bench", {
        layers.LANE_GROUPS: layer(layers.LANE_GROUPS, groups, 1),
        layers.INTERSECTIONS: layer(layers.INTERSECTIONS, [shapely.box(-10, -10, 10, 10)], 100),
        layers.BOUNDARIES: layer(layers.BOUNDARIES, bounds, 200),
        layers.WALKWAYS: layer(layers.WALKWAYS, walks, 300),
        layers.CROSSWALKS: layer(layers.CROSSWALKS, zebras, 400),
    })


def random_boxes(rng: np.random.Generator, n: int) -> tuple[np.ndarray, list[str]]:
    """n cars / pedestrians on the crossing's roads, global (n, 7)."""
    along = rng.uniform(-60, 60, n)
    lane = rng.choice([-5.25, -1.75, 1.75, 5.25], n)
    vertical = rng.random(n) < 0.5
    x, y = np.where(vertical, lane, along), np.where(vertical, along, lane)
    car = rng.random(n) < 0.8
    size = np.where(car[:, None], [4.6, 1.9, 1.6], [0.6, 0.6, 1.8])
    yaw = np.where(vertical, np.pi / 2, 0.0) + np.where(lane > 0, 0.0, np.pi)
    boxes = np.column_stack([x, y, size[:, 2] / 2, size, yaw])
    return boxes, ["vehicle" if c else "pedestrian" for c in car]


def slab(origin: np.ndarray, direction: np.ndarray, box: np.ndarray) -> float:
    """Naive scalar ray / oriented-box test, inf for a miss."""
    c, s = np.cos(box[6]), np.sin(box[6])
    rel = origin - box[:3]
    o = (c * rel[0] + s * rel[1], -s * rel[0] + c * rel[1], rel[2])
    d = (c * direction[0] + s * direction[1], -s * direction[0] + c * direction[1], direction[2])
    t_near, t_far = -np.inf, np.inf
    for k in range(3):
        half = box[3 + k] / 2
        dk = d[k] if abs(d[k]) > 1e-12 else 1e-12
        t1, t2 = (-half - o[k]) / dk, (half - o[k]) / dk
        t_near, t_far = max(t_near, min(t1, t2)), min(t_far, max(t1, t2))
    return t_near if t_near <= t_far and t_near > 0 else np.inf


def naive_trace(origin: np.ndarray, direction: np.ndarray, boxes: np.ndarray,
                unions: list[tuple[int, shapely.Geometry]]) -> int:
    """Material / class code of the first hit of one ray (-1 sky, 100 + k box k)."""
    best, code = np.inf, -1
    for k, box in enumerate(boxes):
        t = slab(origin, direction, box)
        if t < best:
            best, code = t, 100 + k
    if direction[2] < 0 and -origin[2] / direction[2] < best:
        x, y = origin[:2] - origin[2] / direction[2] * direction[:2]
        code = 0
        for material, union in reversed(unions):
            if shapely.contains_xy(union, x, y):
                code = material
                break
    return code


def naive_camera(render_map: RenderMap, boxes: np.ndarray, names: list[str], ego: np.ndarray,
                 rig: CameraRig, unions: list[tuple[int, shapely.Geometry]]) -> np.ndarray:
    cam2world = np.linalg.inv(world_to_camera(ego, rig))
    origin, k_inv = cam2world[:3, 3], np.linalg.inv(rig.intrinsic)
    image = np.zeros((rig.height, rig.width, 3), np.uint8)
    for v in range(rig.height):
        for u in range(rig.width):
            direction = cam2world[:3, :3] @ (k_inv @ np.array([u + 0.5, v + 0.5, 1.0]))
            code = naive_trace(origin, direction, boxes, unions)
            if code >= 100:
                image[v, u] = CLASS_COLORS[names[code - 100]]
            elif code >= 0:
                image[v, u] = GROUND_COLORS[code]
            else:
                image[v, u] = (150, 190, 235)
    return image


def naive_lidar(boxes: np.ndarray, ego: np.ndarray, unions: list[tuple[int, shapely.Geometry]],
                beams: int, steps: int, max_range: float = 80.0) -> np.ndarray:
    lidar2world = lidar_to_world(ego)
    origin = lidar2world[:3, 3]
    points = []
    for direction in beam_directions(beams, steps).reshape(-1, 3):
        world_dir = lidar2world[:3, :3] @ direction
        best = min((slab(origin, world_dir, b) for b in boxes), default=np.inf)
        if world_dir[2] < 0:
            best = min(best, -origin[2] / world_dir[2])
        if best <= max_range:
            naive_trace(origin, world_dir, boxes, unions)  # material for the intensity
            points.append(direction * best)
    return np.array(points)


def ms_per_call(fn: Callable[[], object], repeats: int) -> float:
    """Median wall time in ms (robust to other processes on a shared machine)."""
    fn()  # warm caches (backdrop, STRtrees)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times)) * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--boxes", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=9)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    map_api = crossing_map()
    render_map = build_render_map(map_api)
    unions = [(int(layer.material), shapely.union_all(layer.polygons))
              for layer in render_map.layers if len(layer.polygons)]
    boxes, names = random_boxes(rng, args.boxes)
    ego = np.array([-30.0, -1.75, 0.0])
    small = default_camera_rigs(*SMALL)["CAM_F0"]
    full = default_camera_rigs(640, 360)["CAM_F0"]

    ours_small = ms_per_call(lambda: render_camera(render_map, boxes, names, ego, small),
                             args.repeats)
    base_small = ms_per_call(lambda: naive_camera(render_map, boxes, names, ego, small, unions), 1)
    ours_full = ms_per_call(lambda: render_camera(render_map, boxes, names, ego, full),
                            args.repeats)
    beams, steps = SMALL_SWEEP
    ours_sweep = ms_per_call(lambda: cast_lidar(render_map, boxes, ego, np.random.default_rng(0),
                                                beams, steps), args.repeats)
    base_sweep = ms_per_call(lambda: naive_lidar(boxes, ego, unions, beams, steps), 1)
    ours_full_sweep = ms_per_call(lambda: cast_lidar(render_map, boxes, ego,
                                                     np.random.default_rng(0)), args.repeats)
    print(f"{args.boxes} boxes on a 4-way crossing")
    print(f"{'':40s} {'ours ms':>10s} {'loop ms':>10s} {'ratio':>8s}")
    print(f"{f'camera {SMALL[0]}x{SMALL[1]}':40s} {ours_small:10.2f} {base_small:10.1f} "
          f"{base_small / ours_small:7.0f}x")
    print(f"{f'lidar {beams} beams x {steps} steps':40s} {ours_sweep:10.2f} "
          f"{base_sweep:10.1f} {base_sweep / ours_sweep:7.0f}x")
    print(f"{'camera 640x360 (ours only)':40s} {ours_full:10.2f}")
    print(f"{'lidar 32 beams x 1024 steps (ours only)':40s} {ours_full_sweep:10.2f}")


if __name__ == "__main__":
    main()
