"""Reading navsim's synthetic scene pickles (navsim/synthetic.py)."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest

from flowdrive_pipeline.errors import DataError
from flowdrive_pipeline.navsim.foreign_pickle import foreign_loads
from flowdrive_pipeline.navsim.nuplan_objects import NUPLAN_NAMES
from flowdrive_pipeline.navsim.synthetic import read_synthetic_scene
from flowdrive_pipeline.synth.output.synthetic_pickles import scene_pickle
from tests.synth.output.openscene_frames import EGO_POSE, scene_frames


def _write(tmp_path: Path, data: bytes) -> Path:
    path = tmp_path / "0123456789abcdef0.pkl"
    path.write_bytes(data)
    return path


def test_reads_the_frames_of_a_pickle_with_nuplan_objects(tmp_path: Path) -> None:
    data = scene_pickle(scene_frames(14), 4, 8, ("CAM_F0",), None, "a" * 16)
    scene = read_synthetic_scene(_write(tmp_path, data), "navhard_two_stage")
    assert len(scene.frames) == 12 and scene.num_history == 4
    assert scene.token == scene.frames[3].token and scene.previous_token == scene.frames[2].token
    np.testing.assert_allclose(scene.frames[-1].ego.pose, EGO_POSE)
    assert scene.frames[0].traffic_lights == ((1049, True), (1050, False))


def test_builder_version_1_pickles_with_plain_lists_still_read(tmp_path: Path) -> None:
    """Version 1 kept plain lists / dicts of numpy in extended_*; the scene comes from
    `frames` alone, so it reads the same."""
    data = scene_pickle(scene_frames(14), 4, 8, ("CAM_F0",), None, "a" * 16)
    new = read_synthetic_scene(_write(tmp_path, data), "navhard_two_stage")
    old = foreign_loads(data, NUPLAN_NAMES)
    old["extended_traffic_light_data"] = [[(1049, True)]]
    old["extended_detections_tracks"] = [{"boxes": np.zeros((1, 7)), "names": ["vehicle"]}]
    (tmp_path / "v1").mkdir()
    path = _write(tmp_path / "v1", pickle.dumps(old, protocol=5))
    old_scene = read_synthetic_scene(path, "navhard_two_stage")
    assert [f.token for f in old_scene.frames] == [f.token for f in new.frames]
    for a, b in zip(old_scene.frames, new.frames, strict=True):
        np.testing.assert_array_equal(a.ego.pose, b.ego.pose)
        np.testing.assert_array_equal(a.annotations.boxes, b.annotations.boxes)
        assert a.traffic_lights == b.traffic_lights and a.cameras.keys() == b.cameras.keys()


def test_a_nuplan_class_outside_the_allow_list_is_refused(tmp_path: Path) -> None:
    forbidden = pickle.dumps({"scene_metadata": {}, "x": pickle.Pickler}, protocol=5)
    with pytest.raises(DataError, match=r"0123456789abcdef0\.pkl.*forbidden pickle global"):
        read_synthetic_scene(_write(tmp_path, forbidden), "navhard_two_stage")
