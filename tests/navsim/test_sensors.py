from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.navsim.logs import read_log, write_log
from flowdrive_pipeline.navsim.sensors import (
    frame_camera,
    frame_lidar,
    read_camera,
    read_pcd,
    write_camera,
    write_pcd,
)
from flowdrive_pipeline.workspace import Workspace

from .conftest import make_log_frames


def _points(n: int) -> np.ndarray:
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(n, 6)).astype(np.float32)  # (N, 6)
    pts[:, 4] = np.arange(n) % 32  # ring
    pts[:, 5] = np.arange(n) % 5  # lidar_id
    return pts


def test_pcd_round_trip_returns_fields_by_points(tmp_path: Path) -> None:
    pts = _points(1000)
    write_pcd(tmp_path / "a.pcd", pts)
    got = read_pcd(tmp_path / "a.pcd")
    assert got.shape == (6, 1000) and got.dtype == np.float32
    np.testing.assert_array_equal(got, pts.T)
    header = (tmp_path / "a.pcd").read_bytes()[:300].decode("ascii", errors="replace")
    assert "FIELDS x y z intensity ring lidar_info\n" in header and "DATA binary\n" in header


def test_empty_pcd(tmp_path: Path) -> None:
    write_pcd(tmp_path / "e.pcd", np.zeros((0, 6), np.float32))
    assert read_pcd(tmp_path / "e.pcd").shape == (6, 0)


def test_truncated_pcd_names_the_counts(tmp_path: Path) -> None:
    path = tmp_path / "t.pcd"
    write_pcd(path, _points(1000))
    data = path.read_bytes()
    path.write_bytes(data[: len(data) - (1000 - 312) * 24])  # 24 bytes per point
    with pytest.raises(
        DataError, match="truncated: header says 1000 points, data holds 312"
    ) as err:
        read_pcd(path)
    assert str(path) in str(err.value)


def test_ascii_pcd_with_mixed_types(tmp_path: Path) -> None:
    path = tmp_path / "a.pcd"
    path.write_text(
        "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z intensity ring lidar_id\nSIZE 4 4 4 4 2 1\n"
        "TYPE F F F F U U\nCOUNT 1 1 1 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n"
        "1.5 2 3 0.25 7 1\n-1 0 0.5 1 31 4\n"
    )
    expected = np.array([[1.5, 2, 3, 0.25, 7, 1], [-1, 0, 0.5, 1, 31, 4]], np.float32).T
    np.testing.assert_array_equal(read_pcd(path), expected)


def test_malformed_and_missing_pcd(tmp_path: Path) -> None:
    (tmp_path / "m.pcd").write_bytes(b"hello world\n")
    with pytest.raises(DataError, match="unknown header line"):
        read_pcd(tmp_path / "m.pcd")
    with pytest.raises(DataError, match="cannot read"):
        read_pcd(tmp_path / "missing.pcd")


def test_camera_round_trip_is_rgb(tmp_path: Path) -> None:
    rgb = np.zeros((16, 24, 3), np.uint8)
    rgb[..., 0] = 250  # pure red
    write_camera(tmp_path / "c.jpg", rgb)
    bgr = cv2.imread(str(tmp_path / "c.jpg"))
    assert bgr[..., 2].mean() > 240 and bgr[..., 0].mean() < 10  # stored as a real red JPEG
    got = read_camera(tmp_path / "c.jpg")
    assert got.shape == (16, 24, 3) and got.dtype == np.uint8
    assert got[..., 0].mean() > 240 and got[..., 2].mean() < 10


def test_missing_or_corrupt_camera(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="not found"):
        read_camera(tmp_path / "missing.jpg")
    (tmp_path / "bad.jpg").write_bytes(b"\xff\xd8garbage")
    with pytest.raises(DataError, match="truncated JPEG"):
        read_camera(tmp_path / "bad.jpg")


def test_frame_sensor_paths_resolve_under_sensor_blobs(workspace: Workspace) -> None:
    frames = make_log_frames(n=1)
    write_log(workspace.logs_dir("test") / "log.pkl", frames)
    frame = read_log(workspace.logs_dir("test") / "log.pkl")[0]
    blobs = workspace.sensor_blobs_dir("test")
    write_pcd(blobs / frame.lidar_path, _points(5))
    write_camera(blobs / frame.cameras["CAM_F0"].data_path, np.full((4, 6, 3), 128, np.uint8))
    assert frame_lidar(workspace, "test", frame).shape == (6, 5)
    assert frame_camera(workspace, "test", frame, "CAM_F0").shape == (4, 6, 3)
    with pytest.raises(DataError, match="has no camera CAM_B0"):
        frame_camera(workspace, "test", frame, "CAM_B0")


def test_truncated_or_wrong_size_images_are_refused(tmp_path: Path) -> None:
    rgb = np.random.default_rng(0).integers(0, 255, (48, 64, 3), dtype=np.uint8)
    write_camera(tmp_path / "ok.jpg", rgb)
    data = (tmp_path / "ok.jpg").read_bytes()
    assert read_camera(tmp_path / "ok.jpg", (48, 64)).shape == (48, 64, 3)
    # cv2 decodes a truncated JPEG to a grey-filled image with only a warning: refused here
    (tmp_path / "cut.jpg").write_bytes(data[: len(data) // 2])
    with pytest.raises(DataError, match="cut.jpg: truncated JPEG"):
        read_camera(tmp_path / "cut.jpg")
    (tmp_path / "padded.jpg").write_bytes(data + b"\x00" * 16)  # trailing padding is fine
    assert read_camera(tmp_path / "padded.jpg").shape == (48, 64, 3)
    with pytest.raises(DataError, match="decodes to 64x48, expected 128x96"):
        read_camera(tmp_path / "ok.jpg", (96, 128))
    cv2.imwrite(str(tmp_path / "ok.png"), rgb)
    png = (tmp_path / "ok.png").read_bytes()
    (tmp_path / "cut.png").write_bytes(png[:-20])
    with pytest.raises(DataError, match="truncated PNG"):
        read_camera(tmp_path / "cut.png")
    (tmp_path / "garbage.jpg").write_bytes(b"\xff\xd8garbage\xff\xd9")
    with pytest.raises(DataError, match="not a readable image"):
        read_camera(tmp_path / "garbage.jpg")
