"""What a frame records of a cone zone: its cones and barrier inside the closed lane."""

from __future__ import annotations

import numpy as np

from flowdrive_pipeline.synth.traffic.snapshot import cone_zone_boxes


def test_cone_zone_closes_the_lane_and_stays_in_it() -> None:
    pose = np.array([10.0, 5.0, 0.3])
    boxes = cone_zone_boxes(pose, 10.0, 2.6)
    assert boxes.shape == (11, 7)
    rel = boxes[:, :2] - pose[:2]
    along = rel @ np.array([np.cos(0.3), np.sin(0.3)])
    across = rel @ np.array([-np.sin(0.3), np.cos(0.3)])
    assert np.all(np.abs(along) <= 5.0) and np.all(np.abs(across) <= 1.3)
