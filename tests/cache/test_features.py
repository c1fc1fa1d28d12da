from __future__ import annotations

import numpy as np

from flowdrive_pipeline.cache.features import (
    camera_feature,
    lidar_bev_feature,
    merged_cloud_xyz,
    status_feature,
)
from flowdrive_pipeline.navsim.scene import EgoStatus


def _image(h: int, w: int, value: int) -> np.ndarray:
    return np.full((h, w, 3), value, np.uint8)


def test_camera_crops_and_stitches_l0_f0_r0() -> None:
    l0, f0, r0 = _image(1080, 1920, 10), _image(1080, 1920, 100), _image(1080, 1920, 200)
    f0[:28] = 255  # TransFuser crops 28 rows top and bottom: this stripe must vanish
    l0[:, :416] = 255  # ... and 416 columns on each side of the side cameras
    out = camera_feature(l0, f0, r0)
    assert out.shape == (3, 256, 1024) and out.dtype == np.uint8
    # widths 1088 | 1920 | 1088 of 4096 -> 272 | 480 | 272 of 1024 columns
    assert np.all(out[:, :, 5:267] == 10)
    assert np.all(out[:, :, 277:747] == 100)
    assert np.all(out[:, :, 757:] == 200)


def test_camera_crop_is_proportional_for_other_resolutions() -> None:
    l0, f0, r0 = _image(540, 960, 10), _image(540, 960, 100), _image(540, 960, 200)
    f0[:14] = 255  # half of 28 rows at half resolution
    l0[:, :208] = 255
    out = camera_feature(l0, f0, r0)
    assert out.shape == (3, 256, 1024)
    assert out.max() <= 200


def test_lidar_bev_histogram_height_range_and_clip() -> None:
    points = np.array(
        [[0.1, 0.1, 1.0]] * 7  # 7 points in one cell -> clipped at 5
        + [[0.1, 0.1, 0.1]]  # below 0.2 m: dropped
        + [[40.0, 0.0, 1.0]]  # outside +-32 m: dropped
        + [[-31.9, 31.9, 1.0]]  # the corner cell x min, y max
        + [[10.1, -5.1, 2.0]]
    )
    bev = lidar_bev_feature(points)
    assert bev.shape == (1, 256, 256) and bev.dtype == np.uint8
    assert bev[0, 128, 128] == 5
    assert bev[0, 0, 255] == 1
    assert bev[0, int((10.1 + 32) / 0.25), int((-5.1 + 32) / 0.25)] == 1
    assert bev.sum() == 7


def test_merged_cloud_is_used_in_the_ego_frame() -> None:
    points = np.zeros((6, 1), np.float32)
    points[:3, 0] = [2.0, 3.0, 0.5]
    np.testing.assert_allclose(merged_cloud_xyz(points), [[2.0, 3.0, 0.5]])


def test_status_is_command_velocity_acceleration() -> None:
    ego = EgoStatus(np.zeros(3), np.array([5.0, 0.5]), np.array([1.0, -1.0]),
                    np.array([0.0, 0.0, 1.0, 0.0]))
    out = status_feature(ego)
    assert out.dtype == np.float32
    np.testing.assert_allclose(out, [0, 0, 1, 0, 5.0, 0.5, 1.0, -1.0])
