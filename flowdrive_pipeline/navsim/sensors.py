"""Sensor blobs: merged LiDAR `.pcd` files and camera JPEGs (reference navsim_v2_metrics.md §4.2).

    write_pcd(path, points)          # (N, 6) float32 x, y, z, intensity, ring, lidar_info
    points = read_pcd(path)          # (6, N) float32, as nuPlan `LidarPointCloud...points`
    rgb = read_camera(path)          # (H, W, 3) uint8 RGB, as navsim `np.array(Image.open())`
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from flowdrive_pipeline.atomic import atomic_path, write_bytes
from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.navsim.scene import Frame
from flowdrive_pipeline.workspace import Workspace

# The merged point cloud's fields, in order. nuplan-devkit pointcloud.py `to_pcd_bin2` (what
# navsim's `Lidar.from_paths` -> `LidarPointCloud.from_buffer(..., "pcd")` calls) looks the
# sixth field up by the name `lidar_info`; navsim's `LidarIndex` calls the same row `lidar_id`.
# `read_pcd` takes whatever names a file has.
PCD_FIELDS: tuple[str, ...] = ("x", "y", "z", "intensity", "ring", "lidar_info")
_PCD_HEADER_KEYS = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT",
                    "POINTS", "DATA")
# PCD TYPE letter + SIZE -> numpy dtype (PCD v0.7 spec).
_PCD_DTYPES = {("F", 4): "<f4", ("F", 8): "<f8", ("I", 1): "i1", ("I", 2): "<i2", ("I", 4): "<i4",
               ("I", 8): "<i8", ("U", 1): "u1", ("U", 2): "<u2", ("U", 4): "<u4", ("U", 8): "<u8"}


def write_pcd(path: Path, points: np.ndarray) -> None:
    """Binary PCD v0.7 with the six float32 `PCD_FIELDS`; points is (N, 6), N may be 0.

    The header is what nuplan-devkit's `PointCloud.parse_header` needs: every line has a value,
    COUNT all 1, VIEWPOINT integers, DATA binary.
    """
    points = np.ascontiguousarray(points, dtype="<f4")  # (N, 6)
    if points.ndim != 2 or points.shape[1] != len(PCD_FIELDS):
        raise ValueError(f"points must be (N, {len(PCD_FIELDS)}), got {points.shape}")
    n = len(points)
    header = (
        "# .PCD v0.7 - Point Cloud Data file format\n"
        "VERSION 0.7\n"
        f"FIELDS {' '.join(PCD_FIELDS)}\n"
        f"SIZE {' '.join(['4'] * 6)}\n"
        f"TYPE {' '.join(['F'] * 6)}\n"
        f"COUNT {' '.join(['1'] * 6)}\n"
        f"WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA binary\n"
    )
    write_bytes(path, header.encode("ascii") + points.tobytes())


def _parse_pcd_header(path: Path, data: bytes) -> tuple[dict[str, list[str]], int]:
    """Header fields (key -> tokens) and the byte offset where point data starts."""
    header: dict[str, list[str]] = {}
    offset = 0
    while "DATA" not in header:
        end = data.find(b"\n", offset)
        if end < 0:
            raise DataError(path, "malformed PCD: header has no DATA line")
        line = data[offset:end].decode("ascii", errors="replace").strip()
        offset = end + 1
        if not line or line.startswith("#"):
            continue
        key, *values = line.split()
        if key not in _PCD_HEADER_KEYS:
            raise DataError(path, f"malformed PCD: unknown header line {line[:40]!r}")
        header[key] = values
    missing = [k for k in ("FIELDS", "SIZE", "TYPE", "POINTS") if k not in header]
    if missing:
        raise DataError(path, f"malformed PCD: header lacks {', '.join(missing)}")
    return header, offset


def _pcd_dtype(path: Path, header: dict[str, list[str]]) -> np.dtype:
    fields, sizes, types = header["FIELDS"], header["SIZE"], header["TYPE"]
    counts = header.get("COUNT", ["1"] * len(fields))
    if not len(fields) == len(sizes) == len(types) == len(counts):
        raise DataError(path, "malformed PCD: FIELDS, SIZE, TYPE and COUNT differ in length")
    parts = []
    for name, size, kind, count in zip(fields, sizes, types, counts, strict=True):
        dtype = _PCD_DTYPES.get((kind, int(size)))
        if dtype is None:
            raise DataError(path, f"malformed PCD: field {name} has TYPE {kind} SIZE {size}")
        parts.append((name, dtype, (int(count),)))
    return np.dtype(parts)


def read_pcd(path: Path) -> np.ndarray:
    """(F, N) float32 point fields (F = 6 for merged clouds) of a binary or ASCII PCD file."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise DataError(path, f"cannot read point cloud ({exc.strerror})") from None
    header, offset = _parse_pcd_header(path, data)
    try:
        dtype = _pcd_dtype(path, header)
        n = int(header["POINTS"][0])
    except (ValueError, IndexError):
        raise DataError(path, "malformed PCD: non-numeric SIZE, COUNT or POINTS") from None
    encoding = header["DATA"][0] if header["DATA"] else ""
    body = data[offset:]
    if encoding == "binary":
        held = len(body) // dtype.itemsize
        if held < n:
            raise DataError(path, f"truncated: header says {n} points, data holds {held}")
        records = np.frombuffer(body, dtype=dtype, count=n)
        columns = [records[name].astype(np.float32).reshape(n, _count(dtype, name))
                   for name in dtype.names]  # F x (N, count)
        return np.concatenate(columns, 1).T.copy()  # (F, N)
    if encoding == "ascii":
        return _read_ascii_points(path, body, n, _width(dtype))
    raise DataError(path, f"unsupported PCD DATA encoding {encoding!r} (binary and ascii only)")


def _count(dtype: np.dtype, name: str) -> int:
    return int(np.prod(dtype[name].shape))


def _width(dtype: np.dtype) -> int:
    return sum(_count(dtype, name) for name in dtype.names)


def _read_ascii_points(path: Path, body: bytes, n: int, width: int) -> np.ndarray:
    lines = body.decode("ascii", errors="replace").splitlines()
    rows = [line.split() for line in lines if line.strip()]
    if len(rows) < n:
        raise DataError(path, f"truncated: header says {n} points, data holds {len(rows)}")
    try:
        points = np.array(rows[:n], dtype=np.float32).reshape(n, width)  # (N, F)
    except ValueError:
        raise DataError(path, f"malformed PCD: ASCII rows are not {width} numbers") from None
    return points.T.copy()


# libjpeg decodes a truncated JPEG to a grey-filled image with only a warning on stderr, so the
# file's end marker is checked before decoding (JPEG: EOI FFD9; PNG: the IEND chunk).
_JPEG_SOI, _JPEG_EOI = b"\xff\xd8", b"\xff\xd9"
_PNG_SIGNATURE, _PNG_IEND = b"\x89PNG\r\n\x1a\n", b"IEND\xaeB`\x82"


def check_image_complete(path: Path, data: bytes) -> None:
    """DataError when a JPEG or PNG file lacks its end marker (truncated); trailing zero
    padding is allowed."""
    tail = data[-4096:].rstrip(b"\x00")
    if data.startswith(_JPEG_SOI) and not tail.endswith(_JPEG_EOI):
        raise DataError(path, f"truncated JPEG ({len(data)} bytes, no end-of-image marker)")
    if data.startswith(_PNG_SIGNATURE) and not tail.endswith(_PNG_IEND):
        raise DataError(path, f"truncated PNG ({len(data)} bytes, no IEND chunk)")


def read_camera(path: Path, expected_hw: tuple[int, int] | None = None) -> np.ndarray:
    """(H, W, 3) uint8 RGB image; a truncated file, or one that decodes to another size than
    `expected_hw` (H, W), is a DataError."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "camera image not found")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise DataError(path, f"cannot read camera image ({exc.strerror})") from None
    check_image_complete(path, data)
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise DataError(path, "camera image is not a readable image")
    if expected_hw is not None and bgr.shape[:2] != tuple(expected_hw):
        raise DataError(path, f"camera image decodes to {bgr.shape[1]}x{bgr.shape[0]}, "
                              f"expected {expected_hw[1]}x{expected_hw[0]}")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def write_camera(path: Path, rgb: np.ndarray, quality: int = 90) -> None:
    """Write an (H, W, 3) uint8 RGB image as JPEG, atomically."""
    with atomic_path(path) as tmp:
        bgr = cv2.cvtColor(np.ascontiguousarray(rgb, dtype=np.uint8), cv2.COLOR_RGB2BGR)
        if not cv2.imwrite(str(tmp), bgr, [cv2.IMWRITE_JPEG_QUALITY, quality]):
            raise OSError(f"cv2 could not write {path}")


def frame_lidar(workspace: Workspace, data_split: str, frame: Frame) -> np.ndarray:
    """(6, N) merged point cloud of a frame (`lidar_path` is relative to sensor_blobs/<split>/)."""
    blobs = workspace.sensor_blobs_dir(data_split)
    if frame.lidar_path is None:
        raise DataError(blobs, f"frame {frame.token} has no lidar_path")
    return read_pcd(blobs / frame.lidar_path)


def frame_camera(workspace: Workspace, data_split: str, frame: Frame, camera: str) -> np.ndarray:
    """(H, W, 3) RGB image of one camera (e.g. "CAM_F0") of a frame."""
    blobs = workspace.sensor_blobs_dir(data_split)
    if camera not in frame.cameras:
        raise DataError(blobs, f"frame {frame.token} has no camera {camera}")
    return read_camera(blobs / frame.cameras[camera].data_path)
