"""The scene model's own helpers (navsim/scene.py)."""

from __future__ import annotations

import numpy as np

from flowdrive_pipeline.navsim.scene import Annotations


def _annotations(rows: list[tuple[str, float, float, float]]) -> Annotations:
    """(name, x, y, yaw) boxes: vehicles 4.5 x 2 m, pedestrians 0.6 x 0.6 m."""
    boxes = np.array([
        [x, y, 0.0, *((4.5, 2.0, 1.6) if name == "vehicle" else (0.6, 0.6, 1.7)), yaw]
        for name, x, y, yaw in rows
    ])  # fmt: skip
    names, tracks = tuple(r[0] for r in rows), tuple(str(k) for k in range(len(rows)))
    return Annotations(boxes, names, np.zeros((len(rows), 3)), tracks)


def test_overlapping_pairs_boxes_whose_footprints_meet() -> None:
    a = _annotations([
        ("vehicle", 10.0, 0.0, 0.0),
        ("pedestrian", 12.0, 0.5, 0.0),  # inside the car's front half
        ("pedestrian", 10.0, 1.5, 0.0),  # 0.2 m clear of its side (half widths 1 + 0.3)
        ("vehicle", 0.0, 0.0, np.pi / 2),  # turned: 2 m wide along x, 4.5 m long along y
        ("pedestrian", 0.0, 2.0, 0.0),  # inside it only because it is turned
    ])  # fmt: skip
    assert a.overlapping("pedestrian", "vehicle").tolist() == [[1, 0], [4, 3]]


def test_overlapping_is_empty_without_one_of_the_kinds() -> None:
    a = _annotations([("vehicle", 0.0, 0.0, 0.0), ("vehicle", 1.0, 0.0, 0.0)])
    assert a.overlapping("pedestrian", "vehicle").shape == (0, 2)
    assert Annotations.empty().overlapping("pedestrian", "vehicle").shape == (0, 2)
