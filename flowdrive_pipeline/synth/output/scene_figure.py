"""Scene preview PNG: a bird's-eye view of the map and agents beside the front camera images.

Left: the map around the ego in the current ego frame (x forward points up, y left points left):
roadblocks, intersections, walkways, crosswalks, lane baselines, the route roadblocks
highlighted, lane connectors with a traffic light drawn red / green, the frame's annotated boxes
coloured by class, the ego footprint and the logged past and future ego poses. Right: CAM_L0,
CAM_F0, CAM_R0 (whatever of them `images` holds, then any other cameras) side by side.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import shapely
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection, PolyCollection
from matplotlib.figure import Figure

from flowdrive_pipeline.atomic import atomic_path
from flowdrive_pipeline.geometry import box_corners, ego_corners, global_to_local
from flowdrive_pipeline.navsim import map_api as layers
from flowdrive_pipeline.navsim.map_api import MapAPI
from flowdrive_pipeline.navsim.scene import CAMERA_NAMES, Scene

VIEW_RADIUS = 40.0  # m around the ego
PREFERRED_CAMERAS = ("CAM_L0", "CAM_F0", "CAM_R0")
# (layer, face colour, edge colour, z-order) painted bottom to top.
AREA_STYLES: tuple[tuple[str, str, str, float], ...] = (
    (layers.WALKWAYS, "#efe7d4", "none", 1.0),
    (layers.CARPARK_AREAS, "#e3dccb", "none", 1.1),
    (layers.LANE_GROUPS, "#d6d6d6", "#b0b0b0", 1.2),
    (layers.LANE_GROUP_CONNECTORS, "#cfcfcf", "none", 1.3),
    (layers.LANES, "none", "#b4b4b4", 1.35),
    (layers.INTERSECTIONS, "#c4c4c4", "#a8a8a8", 1.4),
    (layers.CROSSWALKS, "#ffffff", "#8c8c8c", 1.6),
)
ROUTE_COLOR = "#9cc3ef"
# Matplotlib colours by `gt_names` class (as camera.CLASS_COLORS).
CLASS_COLORS: dict[str, str] = {
    "vehicle": "#285ccc", "pedestrian": "#de3c28", "bicycle": "#c838c8",
    "traffic_cone": "#ff8c00", "barrier": "#e8dc28", "czone_sign": "#ff6ea0",
    "generic_object": "#8e643e",
}


def _to_plot(xy_local: np.ndarray) -> np.ndarray:
    """Ego-frame points (..., 2) -> plot coordinates (..., 2): forward up, left to the left."""
    return np.stack([-xy_local[..., 1], xy_local[..., 0]], -1)


def _exteriors(geometries: np.ndarray, origin: np.ndarray) -> list[np.ndarray]:
    """Exterior rings of polygons (K,) as plot-coordinate arrays."""
    parts = shapely.get_parts(geometries)
    parts = parts[shapely.get_type_id(parts) == 3]
    return [_to_plot(global_to_local(np.asarray(p.exterior.coords)[:, :2], origin)) for p in parts]


def _lines(geometries: np.ndarray, origin: np.ndarray) -> list[np.ndarray]:
    """Line geometries (K,) as plot-coordinate arrays."""
    parts = shapely.get_parts(geometries)
    return [_to_plot(global_to_local(shapely.get_coordinates(p), origin)) for p in parts]


def draw_map(ax: Axes, scene: Scene, map_api: MapAPI) -> None:
    """Map layers around the current ego pose, the route and the traffic lights."""
    frame = scene.current
    origin = frame.ego.pose
    region = shapely.Point(origin[:2]).buffer(VIEW_RADIUS * 1.5)
    route = set(frame.roadblock_ids)
    for name, face, edge, z in AREA_STYLES:
        layer = map_api.layer(name)
        rows = layer.query(region) if len(layer) else np.zeros(0, np.int64)
        on_route = np.isin(layer.fid[rows], list(route)) if name in (
            layers.LANE_GROUPS, layers.LANE_GROUP_CONNECTORS) else np.zeros(len(rows), bool)
        for selected, color, zorder in ((rows[~on_route], face, z),
                                        (rows[on_route], ROUTE_COLOR, z + 0.05)):
            if len(selected):
                ax.add_collection(PolyCollection(_exteriors(layer.geometry[selected], origin),
                                                 facecolors=color, edgecolors=edge,
                                                 linewidths=0.5, zorder=zorder))
    baselines = map_api.layer(layers.BASELINE_PATHS)
    if len(baselines):
        rows = baselines.query(region)
        ax.add_collection(LineCollection(_lines(baselines.geometry[rows], origin),
                                         colors="#7d7d7d", linewidths=0.6, linestyles="--",
                                         zorder=2.0))
    connectors = map_api.layer(layers.LANE_CONNECTORS)
    lights = dict(frame.traffic_lights)
    if lights and len(connectors):
        lit = np.flatnonzero(np.isin(connectors.fid, list(lights)))
        colors = ["#e0201b" if lights[int(f)] else "#1fae3a" for f in connectors.fid[lit]]
        ax.add_collection(LineCollection(_lines(connectors.geometry[lit], origin), colors=colors,
                                         linewidths=2.0, zorder=2.5))


def draw_agents(ax: Axes, scene: Scene) -> None:
    """Annotated boxes by class, the ego footprint, the past and future ego poses."""
    frame = scene.current
    boxes = frame.annotations.boxes  # (N, 7) already in the current ego frame
    if len(boxes):
        corners = box_corners(boxes[:, [0, 1, 6]], boxes[:, 3], boxes[:, 4])  # (N, 4, 2)
        colors = [CLASS_COLORS.get(n, "#808080") for n in frame.annotations.names]
        ax.add_collection(PolyCollection(list(_to_plot(corners)), facecolors=colors,
                                         edgecolors="black", linewidths=0.5, zorder=3.0))
    ego = _to_plot(ego_corners(np.zeros(3)))
    ax.add_collection(PolyCollection([ego], facecolors="#2ca02c", edgecolors="black",
                                     linewidths=0.8, zorder=3.5))
    past = _to_plot(scene.past_trajectory()[:, :2])
    ax.plot(past[:, 0], past[:, 1], "o-", color="#555555", markersize=3, zorder=4, label="past")
    if scene.num_future:
        poses = np.stack([f.ego.pose for f in scene.frames[scene.num_history:]])
        future = _to_plot(global_to_local(poses, frame.ego.pose)[:, :2])
        ax.plot(future[:, 0], future[:, 1], "o-", color="#d62728", markersize=3, zorder=4,
                label="future")
    ax.legend(loc="lower right", fontsize=7)


def _camera_order(images: dict[str, np.ndarray]) -> list[str]:
    others = [c for c in CAMERA_NAMES if c in images and c not in PREFERRED_CAMERAS]
    return [c for c in PREFERRED_CAMERAS if c in images] + others + sorted(
        c for c in images if c not in CAMERA_NAMES)


def write_scene_preview(path: Path, scene: Scene, map_api: MapAPI,
                        images: dict[str, np.ndarray]) -> None:
    """Write one PNG preview of `scene` (BEV left, camera images right) to `path`, atomically."""
    cameras = _camera_order(images)
    aspects = [images[c].shape[1] / max(images[c].shape[0], 1) for c in cameras]
    fig = Figure(figsize=(4.0 * (1.0 + sum(aspects)), 4.0), dpi=100)
    grid = fig.add_gridspec(1, 1 + len(cameras), width_ratios=[1.0, *aspects], wspace=0.05)
    bev = fig.add_subplot(grid[0, 0])
    draw_map(bev, scene, map_api)
    draw_agents(bev, scene)
    bev.set_xlim(-VIEW_RADIUS, VIEW_RADIUS)
    bev.set_ylim(-VIEW_RADIUS, VIEW_RADIUS)
    bev.set_aspect("equal")
    bev.set_facecolor("#f4f4ef")
    command = ("left", "forward", "right", "unknown")[
        int(np.argmax(scene.current.ego.driving_command))]
    bev.set_title(f"{scene.token[:12]}  {scene.map_name}  cmd: {command}", fontsize=8)
    bev.set_xlabel("-y (m)", fontsize=7)
    bev.set_ylabel("x (m)", fontsize=7)
    bev.tick_params(labelsize=6)
    for k, name in enumerate(cameras):
        ax = fig.add_subplot(grid[0, 1 + k])
        ax.imshow(np.asarray(images[name]))
        ax.set_title(name, fontsize=8)
        ax.axis("off")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", bbox_inches="tight")
