"""Pinhole camera renderer for the synthetic world.

Each frame: a sky / ground backdrop split at the true horizon, then the map's ground polygons in
paint order (they all lie on z = 0, so layer order is depth order), then the 3-D boxes of the
agents and static objects with the painter's algorithm (far boxes first, back faces culled).
Every polygon is clipped to the view frustum (near plane and the image sides, Sutherland-Hodgman)
before projection, so geometry behind or beside the camera never wraps into the image. All
vertices of a frame are transformed and projected at once with numpy; cv2.fillPoly fills.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import cv2
import numpy as np
import shapely

from flowdrive_pipeline.synth.map.signals import HEAD_NAMES, HEAD_SIZE, LAMP_STATES, POLE_NAME
from flowdrive_pipeline.synth.sensors.render_map import (
    Material,
    RenderMap,
    build_render_map,
    polygon_ring_ranges,
    polygon_rings,
)
from flowdrive_pipeline.synth.sensors.rigs import CameraRig

__all__ = ["RenderMap", "build_render_map", "render_camera", "world_to_camera", "project"]

NEAR_PLANE = 0.2  # m
VIEW_RANGE = 150.0  # m, ground polygons and boxes farther than this are not drawn
FRUSTUM_MARGIN_PX = 4.0  # clip a little outside the image so clipped edges stay invisible
SHIFT = 3  # cv2 fixed-point bits: vertices at 1/8 px
# cv2's anti-aliased fill grows every polygon by about a pixel (thin lane paint would double
# in width), so fills are exact 8-connected; only box outlines are anti-aliased.
FILL_LINE_TYPE = cv2.LINE_8

SKY_HORIZON = np.array([196.0, 214.0, 232.0])
SKY_ZENITH = np.array([92.0, 142.0, 214.0])
GROUND_COLORS: dict[Material, tuple[int, int, int]] = {
    Material.OFFROAD: (112, 128, 84),  # grass / dirt
    Material.WALKWAY: (172, 166, 154),
    Material.CARPARK: (96, 96, 100),
    Material.ROAD: (72, 72, 76),
    Material.KERB: (196, 194, 188),
    Material.CROSSWALK: (228, 228, 222),
    Material.LANE_DASH: (234, 234, 228),
    Material.EDGE_LINE: (234, 234, 228),
    Material.CENTER_LINE: (232, 188, 56),
}
# Box colour by `gt_names` class (navsim_scenario_utils.py::tracked_object_types).
CLASS_COLORS: dict[str, tuple[int, int, int]] = {
    "vehicle": (40, 92, 204),
    "pedestrian": (222, 60, 40),
    "bicycle": (200, 56, 200),
    "traffic_cone": (255, 140, 0),
    "barrier": (232, 220, 40),
    "czone_sign": (255, 110, 160),
    "generic_object": (142, 100, 62),
    "ego": (160, 160, 160),
    POLE_NAME: (128, 128, 124),
    **dict.fromkeys(HEAD_NAMES.values(), (34, 36, 34)),  # dark housing
}
UNKNOWN_CLASS_COLOR = (128, 128, 128)
# Signal lamps, top to bottom as LAMP_STATES: lit (emissive, not shaded) and unlit lenses.
LIT_LAMP_COLORS = {"red": (255, 36, 24), "yellow": (255, 196, 0), "green": (32, 255, 96)}
UNLIT_LAMP_COLORS = {"red": (72, 30, 28), "yellow": (72, 60, 22), "green": (24, 60, 34)}
HEAD_STATE = {name: state for state, name in HEAD_NAMES.items()}
SUN_DIRECTION = np.array([0.35, 0.25, 0.9]) / np.linalg.norm([0.35, 0.25, 0.9])

# Box corners: index = 4 * (x > 0) + 2 * (y > 0) + (z > 0); faces as corner cycles.
_CORNER_SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)],
                         dtype=np.float64)  # (8, 3)
_FACES = np.array([[4, 6, 7, 5], [0, 2, 3, 1], [2, 6, 7, 3], [0, 4, 5, 1], [1, 5, 7, 3],
                   [0, 4, 6, 2]])  # (6, 4): +x, -x, +y, -y, +z, -z
_FACE_NORMALS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]],
                         dtype=np.float64)  # (6, 3) in the box frame

# Window band of a vehicle's four upright faces, in box-frame signs: 60-88 % of the height,
# the middle 84 % of the face's width.
_WINDOW_SIGNS = _CORNER_SIGNS[_FACES[:4]] * np.array([1.0, 1.0, 0.0])  # (4, 4, 3)
_WINDOW_SIGNS[..., 2] = np.where(_CORNER_SIGNS[_FACES[:4]][..., 2] > 0, 0.76, 0.2)
_WINDOW_SIGNS[:2, :, 1] *= 0.84  # front / back faces: shrink across
_WINDOW_SIGNS[2:, :, 0] *= 0.84  # side faces: shrink along
WINDOW_COLOR = (58, 66, 78)

# Lamp lenses on a signal head's +x face (box-frame signs): 0.3 m squares, 0.38 m apart.
_LAMP_HALF_Y = 0.15 / (HEAD_SIZE[1] / 2)
_LAMP_HALF_Z = 0.15 / (HEAD_SIZE[2] / 2)
_LAMP_CENTRES_Z = np.array([0.38, 0.0, -0.38]) / (HEAD_SIZE[2] / 2)  # red, yellow, green
_LAMP_QUAD = np.array([[1.0, -_LAMP_HALF_Y, -_LAMP_HALF_Z], [1.0, _LAMP_HALF_Y, -_LAMP_HALF_Z],
                       [1.0, _LAMP_HALF_Y, _LAMP_HALF_Z], [1.0, -_LAMP_HALF_Y, _LAMP_HALF_Z]])
_LAMP_SIGNS = _LAMP_QUAD[None] + np.array([[0.0, 0.0, z] for z in _LAMP_CENTRES_Z])[:, None]

_backdrops: dict[tuple, np.ndarray] = {}


def world_to_camera(ego_pose: np.ndarray, rig: CameraRig) -> np.ndarray:
    """(4, 4) global -> camera transform for the ego at rear-axle pose (x, y, heading)."""
    c, s = np.cos(ego_pose[2]), np.sin(ego_pose[2])
    ego2world = np.array([[c, -s, 0.0, ego_pose[0]], [s, c, 0.0, ego_pose[1]],
                          [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
    return np.linalg.inv(ego2world @ rig.sensor2ego)


def project(points: np.ndarray, intrinsic: np.ndarray) -> np.ndarray:
    """Camera points (K, 3) with z > 0 -> continuous pixel coordinates (K, 2) (u right, v down)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        uvw = points @ intrinsic.T  # (K, 3)
        return uvw[:, :2] / uvw[:, 2:3]


def frustum_planes(rig: CameraRig) -> np.ndarray:
    """(5, 4) planes (n, d) in camera coordinates, inside where n·p + d >= 0."""
    (fx, _, cx), (_, fy, cy) = rig.intrinsic[0], rig.intrinsic[1]
    m = FRUSTUM_MARGIN_PX
    return np.array([
        [0.0, 0.0, 1.0, -NEAR_PLANE],
        [fx, 0.0, cx + m, 0.0],  # u >= -m
        [-fx, 0.0, rig.width + m - cx, 0.0],  # u <= W + m
        [0.0, fy, cy + m, 0.0],  # v >= -m
        [0.0, -fy, rig.height + m - cy, 0.0],  # v <= H + m
    ])


def clip_polygon(points: np.ndarray, planes: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman: the part (M, 3) of a convex or concave polygon (K, 3) inside `planes`."""
    for plane in planes:
        if len(points) == 0:
            break
        dist = points @ plane[:3] + plane[3]  # (K,)
        inside = dist >= 0.0
        following = np.concatenate([np.arange(1, len(points)), [0]])  # vertex after each
        crossing = inside != inside[following]
        denominator = np.where(crossing, dist - dist[following], 1.0)
        t = np.where(crossing, dist / denominator, 0.0)
        # Edge i emits its start vertex when inside, then the crossing point when it crosses.
        out = np.empty((2 * len(points), 3))
        out[0::2], out[1::2] = points, points + t[:, None] * (points[following] - points)
        keep = np.empty(2 * len(points), bool)
        keep[0::2], keep[1::2] = inside, crossing
        points = out[keep]
    return points


def to_fixed_point(uv: np.ndarray) -> np.ndarray:
    """Continuous pixel coordinates (K, 2) -> cv2 fixed-point vertices (K, 2) int32.

    cv2 puts integer coordinates at pixel centres; pixel i spans [i, i + 1) here.
    """
    return np.round((uv - 0.5) * (1 << SHIFT)).astype(np.int32)


def backdrop(rig: CameraRig) -> np.ndarray:
    """(H, W, 3) uint8 sky above the true horizon, bare ground below (cached per rig).

    The ego never pitches or rolls, so which pixels look below the horizon depends on the rig only.
    """
    key = (rig.name, rig.width, rig.height, rig.intrinsic.tobytes(), rig.sensor2ego.tobytes())
    if key not in _backdrops:
        u = (np.arange(rig.width) + 0.5 - rig.intrinsic[0, 2]) / rig.intrinsic[0, 0]  # (W,)
        v = (np.arange(rig.height) + 0.5 - rig.intrinsic[1, 2]) / rig.intrinsic[1, 1]  # (H,)
        up = rig.sensor2ego[2, :3]  # world z of the camera axes
        rise = up[0] * u[None, :] + up[1] * v[:, None] + up[2]  # (H, W) z of the ray (u, v, 1)
        elevation = np.arcsin(rise / np.sqrt(u[None, :] ** 2 + v[:, None] ** 2 + 1.0))
        blend = np.clip(elevation / (np.pi / 4), 0.0, 1.0)[..., None]  # (H, W, 1)
        sky = SKY_HORIZON + blend * (SKY_ZENITH - SKY_HORIZON)  # (H, W, 3)
        image = np.where(rise[..., None] < 0.0, np.array(GROUND_COLORS[Material.OFFROAD]), sky)
        _backdrops[key] = image.astype(np.uint8)
    return _backdrops[key].copy()


def view_region(world2cam: np.ndarray, rig: CameraRig, radius: float) -> shapely.Geometry:
    """Ground footprint (a fan) of the camera's horizontal field of view, for map queries."""
    cam2world = np.linalg.inv(world2cam)
    origin, forward = cam2world[:2, 3], cam2world[:2, 2]
    if np.linalg.norm(forward) < 0.3:  # looking nearly straight down or up: take a disc
        return shapely.Point(origin).buffer(radius)
    yaw = np.arctan2(forward[1], forward[0])
    half = np.arctan(rig.width / 2.0 / rig.intrinsic[0, 0]) + np.deg2rad(5.0)
    angles = yaw + np.linspace(-half, half, 9)  # (9,)
    back = origin - 2.0 * forward / np.linalg.norm(forward)
    fan = origin + radius * np.stack([np.cos(angles), np.sin(angles)], 1)  # (9, 2)
    return shapely.Polygon(np.vstack([back, fan]))


def paint_rings(image: np.ndarray, vertices: np.ndarray, starts: np.ndarray,
                ring_polygon: np.ndarray, colors: Sequence[tuple[int, int, int]],
                planes: np.ndarray, intrinsic: np.ndarray) -> None:
    """Fill polygons given as rings of camera-frame vertices (V, 3), one colour per polygon.

    A polygon's rings go to one cv2.fillPoly call, whose even-odd rule leaves the holes open.
    """
    if len(starts) < 2:
        return
    dist = vertices @ planes[:, :3].T + planes[:, 3]  # (V, P)
    ring_min = np.minimum.reduceat(dist, starts[:-1], axis=0)  # (R, P)
    ring_max = np.maximum.reduceat(dist, starts[:-1], axis=0)  # (R, P)
    outside = (ring_max < 0.0).any(1)  # (R,) wholly outside one plane
    straddles = ring_min < 0.0  # (R, P) planes a ring crosses
    inside = ~outside & ~straddles.any(1)  # (R,) rings drawn without clipping
    vertex_inside = np.repeat(inside, np.diff(starts))  # (V,)
    fixed = to_fixed_point(np.where(vertex_inside[:, None], project(vertices, intrinsic), 0.0))
    for polygon, (first, last) in enumerate(polygon_ring_ranges(ring_polygon)):
        contours = []
        for r in range(first, last):
            if outside[r]:
                continue
            if straddles[r].any():
                clipped = clip_polygon(vertices[starts[r]:starts[r + 1]], planes[straddles[r]])
                if len(clipped) >= 3:
                    contours.append(to_fixed_point(project(clipped, intrinsic)))
            else:
                contours.append(fixed[starts[r]:starts[r + 1]])
        if contours:
            cv2.fillPoly(image, contours, colors[polygon], lineType=FILL_LINE_TYPE, shift=SHIFT)


def paint_ground(image: np.ndarray, render_map: RenderMap, world2cam: np.ndarray,
                 rig: CameraRig, planes: np.ndarray) -> None:
    """Paint the map's ground layers (z = 0) in order."""
    region = view_region(world2cam, rig, VIEW_RANGE)
    for layer in render_map.layers:
        xy, starts, ring_polygon = polygon_rings(layer.near(region))  # (V, 2)
        if len(xy) == 0:
            continue
        world = np.column_stack([xy, np.zeros(len(xy)), np.ones(len(xy))])  # (V, 4)
        vertices = (world @ world2cam.T)[:, :3]  # (V, 3)
        color = GROUND_COLORS[layer.material]
        paint_rings(image, vertices, starts, ring_polygon, [color] * (ring_polygon[-1] + 1),
                    planes, rig.intrinsic)


def box_points(boxes: np.ndarray, signs: np.ndarray) -> np.ndarray:
    """Points (N, *S, 3) at box-frame `signs` (*S, 3) (±1 = the faces) of boxes (N, 7)."""
    half = boxes.reshape(-1, *([1] * (signs.ndim - 1)), 7)[..., 3:6] / 2.0 * signs  # (N, *S, 3)
    yaw = boxes[:, 6].reshape(-1, *([1] * (signs.ndim - 1)))
    c, s = np.cos(yaw), np.sin(yaw)
    centre = boxes.reshape(-1, *([1] * (signs.ndim - 1)), 7)
    return np.stack([c * half[..., 0] - s * half[..., 1] + centre[..., 0],
                     s * half[..., 0] + c * half[..., 1] + centre[..., 1],
                     half[..., 2] + centre[..., 2]], -1)


def box_corners_3d(boxes: np.ndarray) -> np.ndarray:
    """Corners (N, 8, 3) of boxes (N, 7) x, y, z_center, length, width, height, yaw."""
    return box_points(boxes, _CORNER_SIGNS)


def shade(color: tuple[int, int, int], normal: np.ndarray) -> tuple[int, int, int]:
    """Lambert-shaded face colour (ambient 0.55) for a world-frame unit normal (3,)."""
    factor = 0.55 + 0.45 * max(0.0, float(normal @ SUN_DIRECTION))
    return tuple(int(round(channel * factor)) for channel in color)


def paint_polygon(image: np.ndarray, points: np.ndarray, planes: np.ndarray,
                  intrinsic: np.ndarray, color: tuple[int, int, int], outline: bool) -> None:
    """Clip a camera-frame polygon (K, 3) to the frustum, fill it, optionally outline it."""
    outside = points @ planes[:, :3].T + planes[:, 3] < 0.0  # (K, P)
    if outside.all(0).any():  # wholly beyond one plane
        return
    crossed = outside.any(0)  # (P,)
    if crossed.any():
        points = clip_polygon(points, planes[crossed])
        if len(points) < 3:
            return
    contour = to_fixed_point(project(points, intrinsic))
    cv2.fillPoly(image, [contour], color, lineType=FILL_LINE_TYPE, shift=SHIFT)
    if outline:
        edge = tuple(int(v * 0.6) for v in color)
        cv2.polylines(image, [contour], True, edge, 1, lineType=cv2.LINE_AA, shift=SHIFT)


def paint_boxes(image: np.ndarray, boxes: np.ndarray, names: Sequence[str],
                world2cam: np.ndarray, rig: CameraRig, planes: np.ndarray) -> None:
    """Painter's algorithm: boxes far to near, front faces only (they never overlap in a box).

    Vehicles get a dark window band on their side, front and back faces; signal heads their
    three lamps on the +x face (the one facing the approach), the frame's state lit.
    """
    if len(boxes) == 0:
        return
    camera = np.linalg.inv(world2cam)[:3, 3]  # (3,) camera position, global
    c, s = np.cos(boxes[:, 6]), np.sin(boxes[:, 6])
    rot = np.stack([np.stack([c, -s, 0 * c], -1), np.stack([s, c, 0 * c], -1),
                    np.tile([0.0, 0.0, 1.0], (len(boxes), 1))], -2)  # (N, 3, 3)
    normals = np.einsum("nij,fj->nfi", rot, _FACE_NORMALS)  # (N, 6, 3)
    faces = box_points(boxes, _CORNER_SIGNS[_FACES])  # (N, 6, 4, 3)
    facing = np.einsum("nfi,nfi->nf", normals, camera - faces.mean(2)) > 0.0  # (N, 6)
    # Distance from the camera to each box's nearest point orders disjoint boxes robustly.
    local = np.einsum("nji,nj->ni", rot, camera - boxes[:, :3])  # (N, 3) camera in box frames
    nearest = np.clip(local, -boxes[:, 3:6] / 2.0, boxes[:, 3:6] / 2.0)
    distance = np.linalg.norm(local - nearest, axis=1)  # (N,)
    to_cam = world2cam[:3, :3].T

    def in_camera(points: np.ndarray) -> np.ndarray:
        return points @ to_cam + world2cam[:3, 3]

    corners = in_camera(box_corners_3d(boxes))  # (N, 8, 3)
    culled = ((corners @ planes[:, :3].T + planes[:, 3]) < 0.0).all(1).any(-1)  # (N,)
    for n in np.argsort(-distance, kind="stable"):
        if distance[n] > VIEW_RANGE or culled[n]:
            continue
        base = CLASS_COLORS.get(names[n], UNKNOWN_CLASS_COLOR)
        windows = box_points(boxes[n:n + 1], _WINDOW_SIGNS)[0] if names[n] == "vehicle" else None
        for f in np.flatnonzero(facing[n]):
            paint_polygon(image, in_camera(faces[n, f]), planes, rig.intrinsic,
                          shade(base, normals[n, f]), outline=True)
            if windows is not None and f < 4:
                paint_polygon(image, in_camera(windows[f]), planes, rig.intrinsic,
                              shade(WINDOW_COLOR, normals[n, f]), outline=False)
            if f == 0 and names[n] in HEAD_STATE:
                paint_lamps(image, boxes[n], HEAD_STATE[names[n]], in_camera, planes, rig)


def paint_lamps(image: np.ndarray, head: np.ndarray, state: str, in_camera: Callable,
                planes: np.ndarray, rig: CameraRig) -> None:
    """The three lenses of a signal head (7,), the one of `state` lit (emissive: unshaded)."""
    lenses = box_points(head[None], _LAMP_SIGNS)[0]  # (3, 4, 3) global
    for lamp, quad in zip(LAMP_STATES, lenses, strict=True):
        color = LIT_LAMP_COLORS[lamp] if lamp == state else UNLIT_LAMP_COLORS[lamp]
        paint_polygon(image, in_camera(quad), planes, rig.intrinsic, color, outline=False)


def render_camera(render_map: RenderMap, boxes: np.ndarray, names: Sequence[str],
                  ego_pose: np.ndarray, rig: CameraRig) -> np.ndarray:
    """RGB image (H, W, 3) uint8 of the scene seen by `rig` on the ego at `ego_pose` (3,).

    `boxes` (N, 7) are global x, y, z_center, length, width, height, yaw; `names` their classes.
    """
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
    if len(names) != len(boxes):
        raise ValueError(f"{len(boxes)} boxes but {len(names)} names")
    valid = np.isfinite(boxes).all(1) & (boxes[:, 3:6] > 0).all(1)  # skip degenerate boxes
    if not valid.all():
        boxes, names = boxes[valid], [n for n, ok in zip(names, valid, strict=True) if ok]
    world2cam = world_to_camera(np.asarray(ego_pose, dtype=np.float64), rig)
    planes = frustum_planes(rig)
    image = backdrop(rig)
    paint_ground(image, render_map, world2cam, rig, planes)
    paint_boxes(image, boxes, names, world2cam, rig, planes)
    return image
