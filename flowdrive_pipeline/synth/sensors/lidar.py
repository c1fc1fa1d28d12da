"""Spinning multi-beam LiDAR for the synthetic world, ray-cast analytically.

Every ray of a sweep (beam elevation × azimuth step) is intersected with the ground plane z = 0
and with the boxes of the frame (ray / oriented-box slab test); the nearest hit wins, rays that
hit nothing within `max_range` are dropped. Boxes are tested only against the azimuth columns
they cover, so the work is proportional to the returns, not rays × boxes.

Output rows follow nuPlan's `LidarIndex` (reference navsim_v2_metrics.md §4.2): x, y, z,
intensity, ring, lidar_id, float32 (the PCD names the last field `lidar_info`, as nuPlan's
reader requires). NAVSIM's cloud merges 5 LiDARs; here `lidar_id` is the 72° azimuth sector of
the return. Signal poles and heads come in as boxes like any object. Note: navsim's
maintainers state the merged cloud is stored in the ego (rear-axle) frame (navsim issue #71);
`frame="ego"` gives that, the default is the LiDAR frame of `rigs.LIDAR2EGO`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np

from flowdrive_pipeline.geometry import normalize_angle
from flowdrive_pipeline.synth.map.signals import HEAD_NAMES, POLE_NAME
from flowdrive_pipeline.synth.sensors.render_map import Material, RenderMap, rasterize_materials
from flowdrive_pipeline.synth.sensors.rigs import LIDAR2EGO

ELEVATION_MIN_DEG, ELEVATION_MAX_DEG = -25.0, 10.0  # a 32-beam unit's vertical field of view
NUM_LIDARS = 5
RANGE_NOISE_STD = 0.02  # m
INTENSITY_NOISE_STD = 2.0
MATERIAL_RESOLUTION = 0.1  # m, ground-material grid for intensities near the car
NEAR_GRID_RANGE = 30.0  # m, half-size of that fine grid
# Intensity (0-255) by material: retro-reflective paint and signs bright, asphalt dark.
GROUND_INTENSITY: dict[Material, float] = {
    Material.OFFROAD: 8.0, Material.WALKWAY: 30.0, Material.CARPARK: 14.0, Material.ROAD: 12.0,
    Material.KERB: 40.0, Material.CROSSWALK: 110.0, Material.LANE_DASH: 100.0,
    Material.EDGE_LINE: 100.0, Material.CENTER_LINE: 95.0,
}
CLASS_INTENSITY: dict[str, float] = {
    "vehicle": 60.0, "pedestrian": 25.0, "bicycle": 35.0, "traffic_cone": 150.0,
    "barrier": 80.0, "czone_sign": 200.0, "generic_object": 40.0, "ego": 60.0,
    POLE_NAME: 70.0, **dict.fromkeys(HEAD_NAMES.values(), 45.0),  # signal poles and heads
}
UNKNOWN_CLASS_INTENSITY = 40.0


def beam_directions(num_beams: int, azimuth_steps: int) -> np.ndarray:
    """Unit ray directions (num_beams, azimuth_steps, 3) in the LiDAR frame.

    Ring 0 is the lowest beam; azimuth column j points at 2π j / azimuth_steps (0 = forward,
    counter-clockwise).
    """
    elevation = np.deg2rad(np.linspace(ELEVATION_MIN_DEG, ELEVATION_MAX_DEG, num_beams))  # (B,)
    azimuth = 2.0 * np.pi * np.arange(azimuth_steps) / azimuth_steps  # (A,)
    ce = np.cos(elevation)[:, None]
    return np.stack([
        ce * np.cos(azimuth)[None, :],
        ce * np.sin(azimuth)[None, :],
        np.broadcast_to(np.sin(elevation)[:, None], (num_beams, azimuth_steps)),
    ], -1)


def box_columns(boxes: np.ndarray, azimuth_steps: int) -> list[np.ndarray]:
    """Azimuth columns each box (N, 7) in the LiDAR frame can be hit from (origin at 0)."""
    corners = _footprint(boxes)  # (N, 4, 2)
    centre_azimuth = np.arctan2(boxes[:, 1], boxes[:, 0])  # (N,)
    rel = np.arctan2(corners[..., 1], corners[..., 0]) - centre_azimuth[:, None]  # (N, 4)
    rel = normalize_angle(rel)
    step = 2.0 * np.pi / azimuth_steps
    lo = np.floor((centre_azimuth + rel.min(1)) / step).astype(np.int64) - 1  # (N,)
    hi = np.ceil((centre_azimuth + rel.max(1)) / step).astype(np.int64) + 1
    inside = np.all(np.abs(_to_box_frame(np.zeros((len(boxes), 2)), boxes)) <=
                    boxes[:, 3:5] / 2.0, axis=1)  # sensor over the footprint: every column
    columns = []
    for n in range(len(boxes)):
        span = np.arange(azimuth_steps) if inside[n] else np.arange(lo[n], hi[n] + 1)
        columns.append(np.unique(span % azimuth_steps))
    return columns


def _footprint(boxes: np.ndarray) -> np.ndarray:
    """Footprint corners (N, 4, 2) of boxes (N, 7)."""
    signs = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]], dtype=np.float64)  # (4, 2)
    half = boxes[:, None, 3:5] / 2.0 * signs  # (N, 4, 2)
    c, s = np.cos(boxes[:, 6:7]), np.sin(boxes[:, 6:7])
    return np.stack([c * half[..., 0] - s * half[..., 1] + boxes[:, 0:1],
                     s * half[..., 0] + c * half[..., 1] + boxes[:, 1:2]], -1)


def _to_box_frame(xy: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Points (N, 2), one per box, in the frame of that box (N, 7)."""
    rel = xy - boxes[:, :2]
    c, s = np.cos(boxes[:, 6]), np.sin(boxes[:, 6])
    return np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]], 1)


def box_hits(directions: np.ndarray, boxes: np.ndarray,
             columns: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Nearest box hit per ray: range (B·A,) (inf for none) and box index (B·A,) (-1 for none).

    `directions` (B, A, 3) from the origin; `boxes` (N, 7) in the LiDAR frame. Slab test in
    each box frame (Kay & Kajiya): t_near = max over axes of the entry times, hit when
    t_near <= t_far and t_near > 0.
    """
    num_beams, steps = directions.shape[:2]
    best_t = np.full(num_beams * steps, np.inf)
    best_box = np.full(num_beams * steps, -1, dtype=np.int64)
    counts = np.array([len(c) for c in columns], dtype=np.int64)
    if len(boxes) == 0 or counts.sum() == 0:
        return best_t, best_box
    pair_box = np.repeat(np.repeat(np.arange(len(boxes)), counts), num_beams)  # (K,)
    pair_col = np.repeat(np.concatenate(columns), num_beams)
    pair_beam = np.tile(np.arange(num_beams), counts.sum())
    ray = pair_beam * steps + pair_col  # (K,) flat ray index
    d = directions.reshape(-1, 3)[ray]  # (K, 3)
    b = boxes[pair_box]  # (K, 7)
    c, s = np.cos(b[:, 6]), np.sin(b[:, 6])
    origin = np.stack([-(c * b[:, 0] + s * b[:, 1]), s * b[:, 0] - c * b[:, 1], -b[:, 2]], 1)
    direction = np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]], 1)
    direction = np.where(np.abs(direction) < 1e-12, 1e-12, direction)  # no 0/0 in the slabs
    half = b[:, 3:6] / 2.0  # (K, 3) length, width, height
    t1, t2 = (-half - origin) / direction, (half - origin) / direction  # (K, 3)
    t_near = np.minimum(t1, t2).max(1)
    t_far = np.maximum(t1, t2).min(1)
    hit = (t_near <= t_far) & (t_near > 0.0)
    ray, t, box = ray[hit], t_near[hit], pair_box[hit]
    order = np.lexsort((t, ray))  # by ray, nearest first
    ray, t, box = ray[order], t[order], box[order]
    first = np.ones(len(ray), bool)
    first[1:] = ray[1:] != ray[:-1]
    best_t[ray[first]], best_box[ray[first]] = t[first], box[first]
    return best_t, best_box


def boxes_in_lidar_frame(boxes: np.ndarray, lidar2world: np.ndarray) -> np.ndarray:
    """Global boxes (N, 7) -> LiDAR frame (the LiDAR only yaws with the ego)."""
    world2lidar = np.linalg.inv(lidar2world)
    centres = np.column_stack([boxes[:, :3], np.ones(len(boxes))]) @ world2lidar.T  # (N, 4)
    yaw = boxes[:, 6] - np.arctan2(lidar2world[1, 0], lidar2world[0, 0])
    return np.column_stack([centres[:, :3], boxes[:, 3:6], yaw])


def visible_boxes(boxes: np.ndarray, names: Sequence[str] | None, lidar2world: np.ndarray,
                  max_range: float) -> tuple[np.ndarray, Sequence[str] | None]:
    """Global boxes (N, 7) -> the LiDAR-frame boxes (K, 7) the sensor can see, and their names.

    Degenerate boxes and boxes beyond `max_range` are skipped, and so is a box under the sensor
    (its own car, should the caller pass the ego's box): real merged clouds hold no returns
    from the ego's roof.
    """
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
    if names is not None and len(names) != len(boxes):
        raise ValueError(f"{len(boxes)} boxes but {len(names)} names")
    keep = np.isfinite(boxes).all(1) & (boxes[:, 3:6] > 0).all(1)
    local = boxes_in_lidar_frame(np.where(keep[:, None], boxes, 1.0), lidar2world)  # (N, 7)
    sensor = _to_box_frame(np.zeros((len(local), 2)), local)  # (N, 2) in each box frame
    half = local[:, 3:5] / 2.0
    under_sensor = np.all(np.abs(sensor) <= half, axis=1)
    gap = np.linalg.norm(sensor - np.clip(sensor, -half, half), axis=1)  # to the footprint
    keep &= ~under_sensor & (gap <= max_range)
    if names is not None:
        names = [n for n, ok in zip(names, keep, strict=True) if ok]
    return local[keep], names


def lidar_to_world(ego_pose: np.ndarray) -> np.ndarray:
    """(4, 4) LiDAR -> global transform for the ego at rear-axle pose (x, y, heading)."""
    c, s = np.cos(ego_pose[2]), np.sin(ego_pose[2])
    ego2world = np.array([[c, -s, 0.0, ego_pose[0]], [s, c, 0.0, ego_pose[1]],
                          [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
    return ego2world @ LIDAR2EGO


def lidar_to_ego(points: np.ndarray) -> np.ndarray:
    """A cloud (M, 6) in the LiDAR frame -> the ego frame (columns 3: kept)."""
    out = points.copy()
    out[:, :3] = points[:, :3] @ LIDAR2EGO[:3, :3].T + LIDAR2EGO[:3, 3]
    return out


def cast_lidar(render_map: RenderMap, boxes: np.ndarray, ego_pose: np.ndarray,
               rng: np.random.Generator, num_beams: int = 32, azimuth_steps: int = 1024,
               max_range: float = 80.0, names: Sequence[str] | None = None,
               frame: Literal["lidar", "ego"] = "lidar") -> np.ndarray:
    """One sweep (M, 6) float32 of x, y, z, intensity, ring, lidar_id.

    `boxes` (N, 7) are global x, y, z_center, length, width, height, yaw; `names` (optional)
    their classes for the return intensity. Points are in the LiDAR frame (default) or the ego
    frame (`frame="ego"`, as navsim's merged clouds).
    """
    lidar2world = lidar_to_world(np.asarray(ego_pose, dtype=np.float64))
    local_boxes, names = visible_boxes(boxes, names, lidar2world, max_range)
    directions = beam_directions(num_beams, azimuth_steps)  # (B, A, 3)
    flat = directions.reshape(-1, 3)
    t_box, hit_box = box_hits(directions, local_boxes, box_columns(local_boxes, azimuth_steps))
    height = lidar2world[2, 3]  # the ground z = 0 is `height` below the sensor
    with np.errstate(divide="ignore"):
        t_ground = np.where(flat[:, 2] < 0.0, -height / flat[:, 2], np.inf)  # (B·A,)
    t = np.minimum(t_box, t_ground)
    keep = t <= max_range
    ray, t = np.flatnonzero(keep), t[keep]
    on_box = t_box[ray] <= t_ground[ray]
    t = t + rng.normal(0.0, RANGE_NOISE_STD, len(t))
    xyz = flat[ray] * t[:, None]  # (M, 3)
    intensity = _intensity(render_map, xyz, on_box, hit_box[ray], names, lidar2world, max_range)
    intensity = np.clip(intensity + rng.normal(0.0, INTENSITY_NOISE_STD, len(t)), 0.0, 255.0)
    ring = ray // azimuth_steps
    lidar_id = (ray % azimuth_steps) * NUM_LIDARS // azimuth_steps
    cloud = np.column_stack([xyz, intensity, ring, lidar_id]).astype(np.float32)
    return lidar_to_ego(cloud) if frame == "ego" else cloud


def _intensity(render_map: RenderMap, xyz: np.ndarray, on_box: np.ndarray, box: np.ndarray,
               names: Sequence[str] | None, lidar2world: np.ndarray,
               max_range: float) -> np.ndarray:
    """Return intensity (M,) by material: the box class, or the ground material under the hit."""
    out = np.empty(len(xyz))
    classes = np.array([CLASS_INTENSITY.get(n, UNKNOWN_CLASS_INTENSITY) for n in names]
                       if names is not None else [])
    out[on_box] = classes[box[on_box]] if len(classes) else CLASS_INTENSITY["vehicle"]
    ground = np.flatnonzero(~on_box)
    if len(ground):
        xy = xyz[ground] @ lidar2world[:2, :3].T + lidar2world[:2, 3]  # (G, 2) global
        out[ground] = _GROUND_TABLE[ground_materials(render_map, xy, lidar2world[:2, 3],
                                                     max_range)]
    return out


_GROUND_TABLE = np.array([GROUND_INTENSITY[m] for m in sorted(Material)])


def ground_materials(render_map: RenderMap, xy: np.ndarray, centre: np.ndarray,
                     max_range: float) -> np.ndarray:
    """Material (G,) under global ground points (G, 2) within `max_range` of `centre` (2,).

    Two grids: fine (MATERIAL_RESOLUTION) near the car where the rings are dense and lane
    paint is resolved, 4× coarser beyond NEAR_GRID_RANGE where returns are sparse.
    """
    out = np.zeros(len(xy), dtype=np.int64)
    near = np.abs(xy - centre).max(1) < min(NEAR_GRID_RANGE, max_range)
    for subset, half, resolution in ((near, min(NEAR_GRID_RANGE, max_range), MATERIAL_RESOLUTION),
                                     (~near, max_range, 4 * MATERIAL_RESOLUTION)):
        if not subset.any():
            continue
        grid = rasterize_materials(render_map, centre, half, resolution)
        cell = np.floor((xy[subset] - (centre - half)) / resolution).astype(np.int64)
        cell = np.clip(cell, 0, grid.shape[0] - 1)
        out[subset] = grid[cell[:, 1], cell[:, 0]]
    return out
