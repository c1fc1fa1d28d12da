"""Per-scene prediction figures: front camera with the projected plan, BEV modes, predicted fields.

Camera projection: a fixed, approximate pinhole model of the stitched TransFuser strip. The strip
is l0 | f0 | r0 crops of 1920x1080 images (1088 + 1920 + 1088 px wide, 28 px cropped top and
bottom) resized by 1/4 to 1024x256; the front camera (nuPlan-like CAM_F0, focal 1420 px at
1920x1080, principal point centred) sits 2.0 m ahead of the rear axle, 1.6 m above the ground,
looking forward with no pitch. Ground points (z = 0) of the trajectory are projected with it;
points less than 1 m in front of the camera are dropped. It is approximate for real nuPlan
calibrations (their mounts and pitch differ slightly), exact for the synthetic rig.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from flowdrive_pipeline import atomic  # noqa: E402

STRIP_SCALE = 0.25  # 4096x1024 native strip -> 1024x256
F0_COLUMN0 = 1088  # native column where the f0 crop starts in the strip
CROP_ROWS = 28
FOCAL_PX, CX, CY = 1420.0, 960.0, 540.0
CAMERA_X, CAMERA_HEIGHT = 2.0, 1.6  # metres, ego frame
BEV_EXTENT = (-32.0, 32.0, -32.0, 32.0)  # x_min, x_max, y_min, y_max
# the cached BEV semantic map (cache/targets.py): rows x in [0, 32] m, columns y in [-32, 32] m
SEMANTIC_EXTENT = (0.0, 32.0, -32.0, 32.0)
# colours of its classes: background, road, walkway, centerline, static object, vehicle,
# pedestrian (RGBA; background transparent so the LiDAR shows through)
SEMANTIC_COLOURS = np.array([[1, 1, 1, 0], [0.78, 0.78, 0.78, 0.9], [0.95, 0.85, 0.6, 0.9],
                             [0.45, 0.45, 0.45, 0.95], [1.0, 0.6, 0.0, 0.9], [0.3, 0.3, 0.9, 0.9],
                             [0.9, 0.2, 0.6, 0.9]])


def project_to_strip(xy: np.ndarray) -> np.ndarray:
    """Ego-frame ground points (N, 2) -> strip pixels (M, 2) (u, v), those in front only."""
    depth = xy[:, 0] - CAMERA_X  # camera z (forward)
    keep = depth > 1.0
    X, Z = -xy[keep, 1], depth[keep]  # camera x = right = -y
    u = (F0_COLUMN0 + CX + FOCAL_PX * X / Z) * STRIP_SCALE
    v = (CY - CROP_ROWS + FOCAL_PX * CAMERA_HEIGHT / Z) * STRIP_SCALE
    return np.stack([u, v], -1)


def _bev_axes(ax: plt.Axes, title: str) -> None:
    # plot y (left) to the left of the image: horizontal axis = -y, vertical = x (forward up)
    ax.set_xlim(-BEV_EXTENT[3], -BEV_EXTENT[2])
    ax.set_ylim(BEV_EXTENT[0], BEV_EXTENT[1])
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("-y [m]", fontsize=8)
    ax.set_ylabel("x [m]", fontsize=8)


def draw_semantic_map(ax: plt.Axes, semantic: np.ndarray) -> None:
    """The cached BEV semantic map (128, 256) class ids, in the BEV axes (-y right, x up):
    road light grey, walkway sand, centerlines dark grey, so off-road plans show."""
    x0, x1, y0, y1 = SEMANTIC_EXTENT
    rgba = SEMANTIC_COLOURS[np.clip(semantic.astype(np.int64), 0, len(SEMANTIC_COLOURS) - 1)]
    # rows are x (up), columns y: flip both so x grows upwards and y to the left
    ax.imshow(rgba[::-1, ::-1], extent=(-y1, -y0, x0, x1), interpolation="nearest", zorder=1)


def _draw_plan(
    ax: plt.Axes, poses: np.ndarray, scores: np.ndarray, selected: int, gt: np.ndarray | None
) -> None:
    """All modes shaded by score, the selected one in red, the GT in green (BEV: -y, x)."""
    shade = scores / max(float(scores.max()), 1e-6)
    for n, k in enumerate(np.argsort(scores)):
        ax.plot(
            -poses[k, :, 1],
            poses[k, :, 0],
            color=plt.cm.Blues(0.25 + 0.75 * shade[k]),
            lw=0.8,
            alpha=0.9,
            zorder=3,
            label="modes (darker = higher score)" if n == len(scores) - 1 else None,
        )
    ax.plot(-poses[selected, :, 1], poses[selected, :, 0], "r.-", lw=1.6, ms=3, label="selected",
            zorder=4)
    if gt is not None:
        ax.plot(-gt[:, 1], gt[:, 0], "g.-", lw=1.2, ms=3, label="GT", zorder=4)
    ax.legend(fontsize=6, loc="lower right")


def scene_figure(
    path: Path,
    token: str,
    camera: np.ndarray,
    lidar: np.ndarray,
    poses: np.ndarray,
    scores: np.ndarray,
    selected: int,
    gt: np.ndarray | None = None,
    fields: np.ndarray | None = None,
    field_extent: tuple[float, float, float, float] = BEV_EXTENT,
    semantic: np.ndarray | None = None,
) -> None:
    """Write one PNG: camera (3, 256, 1024) uint8, lidar (256, 256), poses (K, 8, 3),
    fields (2, Hf, Wf) over `field_extent` (x_min, x_max, y_min, y_max), the cached BEV
    semantic map (128, 256) under the plan when given."""
    n_bev = 1 + (0 if fields is None else 2)
    fig = plt.figure(figsize=(max(4 * n_bev, 7), 6.5))  # wide enough for the camera title
    grid = fig.add_gridspec(2, n_bev, height_ratios=[1, 2.2])
    cam_ax = fig.add_subplot(grid[0, :])
    cam_ax.imshow(camera.transpose(1, 2, 0))
    uv = project_to_strip(poses[selected, :, :2])
    cam_ax.plot(uv[:, 0], uv[:, 1], "r.-", lw=1.5, label="selected")
    if gt is not None:
        uv = project_to_strip(gt[:, :2])
        cam_ax.plot(uv[:, 0], uv[:, 1], "g.-", lw=1.0, label="GT")
    cam_ax.set_xlim(0, camera.shape[2])
    cam_ax.set_ylim(camera.shape[1], 0)
    cam_ax.set_title(f"{token}: front strip", fontsize=9)
    cam_ax.legend(fontsize=7, loc="upper right")
    cam_ax.axis("off")
    # rows of the rasters are x, columns y: show transposed-and-flipped so x points up, y left
    extent = (-BEV_EXTENT[3], -BEV_EXTENT[2], BEV_EXTENT[0], BEV_EXTENT[1])
    ax = fig.add_subplot(grid[1, 0])
    ax.imshow(lidar[::-1, ::-1], extent=extent, cmap="gray_r", vmin=0, vmax=0.2, zorder=0)
    if semantic is not None:
        draw_semantic_map(ax, semantic)
    _draw_plan(ax, poses, scores, selected, gt)
    _bev_axes(ax, "BEV: LiDAR, map ahead (grey road)" if semantic is not None else "BEV: LiDAR")
    if fields is not None:
        fx = (-field_extent[3], -field_extent[2], field_extent[0], field_extent[1])
        for i, name in enumerate(("predicted U_risk", "predicted U_lane")):
            ax = fig.add_subplot(grid[1, 1 + i])
            im = ax.imshow(fields[i][::-1, ::-1], extent=fx, cmap="magma")
            fig.colorbar(im, ax=ax, fraction=0.046)
            ax.plot(-poses[selected, :, 1], poses[selected, :, 0], "c.-", lw=1.2, ms=3,
                    label="selected plan")
            ax.legend(fontsize=6, loc="lower right")
            _bev_axes(ax, name)
    fig.tight_layout()
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)
