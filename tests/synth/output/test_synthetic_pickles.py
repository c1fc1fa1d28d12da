"""navsim's synthetic scene pickle: nuPlan objects in `extended_*`, written without nuPlan
(synth/output/synthetic_pickles.py, navsim/nuplan_objects.py, navsim/foreign_pickle.py)."""

from __future__ import annotations

import enum
import pickle

import numpy as np
import pytest

from flowdrive_pipeline.navsim import nuplan_objects as nu
from flowdrive_pipeline.navsim.foreign_pickle import foreign_loads
from flowdrive_pipeline.navsim.splits import load_scenes, load_split
from flowdrive_pipeline.synth.followups import EXTENDED_FRAMES
from flowdrive_pipeline.synth.output.synthetic_pickles import (
    frame_lights,
    global_tracks,
    scene_pickle,
)
from flowdrive_pipeline.workspace import Workspace
from tests.navsim.fake_nuplan import install_fake_nuplan
from tests.navsim.pickle_globals import numpy_1_names, pickle_globals
from tests.synth.output import openscene_frames as osf


def _payload() -> bytes:
    return scene_pickle(osf.scene_frames(4 + 8 + 2), 4, 8, ("CAM_F0",), None, "a" * 16)


def _plain(obj: object) -> object:
    """Nested builtins of an object graph (attributes and slots), to compare two graphs."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, enum.Enum):
        return (type(obj).__name__, obj.value)
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, dict):
        return {k: _plain(v) for k, v in obj.items()}
    if hasattr(obj, "__dict__") or hasattr(obj, "__slots__"):
        slots = [s for c in type(obj).__mro__ for s in getattr(c, "__slots__", ())]
        state = {**getattr(obj, "__dict__", {}), **{s: getattr(obj, s) for s in slots}}
        return (type(obj).__name__, _plain(state))
    return obj


def test_extended_lists_hold_the_frames_after_the_window() -> None:
    """navsim_scenario.py: frame index i >= len(frames) reads extended_*[i - len(frames)]."""
    data = foreign_loads(_payload(), nu.NUPLAN_NAMES)
    assert len(data["frames"]) == 12 and data["scene_metadata"]["num_future_frames"] == 8
    tracks, lights = data["extended_detections_tracks"], data["extended_traffic_light_data"]
    assert len(tracks) == len(lights) == 2
    for j, (track, light) in enumerate(zip(tracks, lights, strict=True)):
        t_us = osf.T0_US + (12 + j) * 500_000  # frames 12 and 13
        assert {o.metadata.timestamp_us for o in track.tracked_objects.tracked_objects} == {t_us}
        assert [x.timestamp for x in light.traffic_lights] == [t_us, t_us]
    with pytest.raises(ValueError, match="need 4 \\+ 8"):
        scene_pickle(osf.scene_frames(11), 4, 8, (), None, "a" * 16)
    frames = osf.scene_frames(13)
    frames[12]["anns"]["gt_names"][0] = "tram"
    with pytest.raises(ValueError, match="'tram' has no nuPlan"):
        scene_pickle(frames, 4, 8, (), None, "a" * 16)


def test_opcodes_name_nuplans_classes_and_numpy_1_only() -> None:
    named = set(pickle_globals(_payload()))
    foreign = {g for g in named if g[0].startswith("nuplan.")}
    # every class navsim finds there (Point2D only as StateSE2's base, never an instance)
    assert foreign == set(nu.NUPLAN_NAMES.values()) - {nu.NUPLAN_NAMES[nu.Point2D]}
    rest = named - foreign
    assert all(m == "numpy" or m.startswith(("numpy.core.", "numpy.dtypes")) for m, _ in rest)
    assert not any("flowdrive" in m or m.startswith("numpy._core") for m, _ in named)


def test_round_trip_through_our_restricted_reader_keeps_every_value() -> None:
    frame = osf.openscene_frame(12)
    data = foreign_loads(_payload(), nu.NUPLAN_NAMES)
    assert _plain(data["extended_detections_tracks"][0]) == _plain(global_tracks(frame))
    assert _plain(data["extended_traffic_light_data"][0]) == _plain(frame_lights(frame))
    objects = data["extended_detections_tracks"][0].tracked_objects.tracked_objects
    assert [o.tracked_object_type for o in objects] == [  # nuPlan's __init__ order, by type
        nu.TrackedObjectType.VEHICLE, nu.TrackedObjectType.PEDESTRIAN,
        nu.TrackedObjectType.TRAFFIC_CONE,
    ]  # fmt: skip
    np.testing.assert_allclose(
        [objects[0].box.center.x, objects[0].box.center.y, objects[0].box.center.heading],
        osf.VEHICLE_GLOBAL,
        atol=1e-9,
    )


@numpy_1_names
def test_plain_pickle_load_gives_nuplans_objects(monkeypatch: pytest.MonkeyPatch) -> None:
    """With (a stand-in of) nuPlan importable, plain pickle.loads builds its classes."""
    fake = install_fake_nuplan(monkeypatch)
    types = fake["nuplan.common.actor_state.tracked_objects_types"].TrackedObjectType
    maps = fake["nuplan.common.maps.maps_datatypes"]
    data = pickle.loads(_payload())
    tracks = data["extended_detections_tracks"][0]
    assert type(tracks).__name__ == "DetectionsTracks" and type(tracks).__module__ != nu.__name__
    objects = tracks.tracked_objects
    (vehicle,) = objects.get_tracked_objects_of_type(types.VEHICLE)
    (pedestrian,) = objects.get_tracked_objects_of_type(types.PEDESTRIAN)
    (cone,) = objects.get_tracked_objects_of_type(types.TRAFFIC_CONE)
    assert objects.get_tracked_objects_of_type(types.BICYCLE) == []
    assert isinstance(vehicle, fake["nuplan.common.actor_state.agent"].Agent)
    assert isinstance(cone, fake["nuplan.common.actor_state.static_object"].StaticObject)
    center = vehicle.box.center
    np.testing.assert_allclose([center.x, center.y, center.heading], osf.VEHICLE_GLOBAL)
    assert (vehicle.box.length, vehicle.box.width, vehicle.box.height) == (4.6, 1.9, 1.6)
    np.testing.assert_allclose(vehicle.velocity.array, osf.VEHICLE_VELOCITY_GLOBAL, atol=1e-12)
    np.testing.assert_allclose(pedestrian.velocity.array, osf.PEDESTRIAN_VELOCITY_GLOBAL,
                               atol=1e-12)  # fmt: skip
    np.testing.assert_allclose(vehicle.box.geometry.mean(0), osf.VEHICLE_GLOBAL[:2])
    assert vehicle.track_token == "track-2" and vehicle.token == "inst12-2"
    assert vehicle._initial_time_stamp.time_us == osf.T0_US + 12 * 500_000
    assert cone.velocity.x == 0.0 and cone.center.y == pytest.approx(53.0)
    red, green = data["extended_traffic_light_data"][1].traffic_lights
    assert type(red) is maps.TrafficLightStatusData and red.lane_connector_id == 1049
    assert red.status == maps.TrafficLightStatusType.RED and red.status is not green.status
    assert green.status is maps.TrafficLightStatusType.GREEN


def _expected_global(scene_frame) -> dict[str, tuple]:  # noqa: ANN001
    """{track token: (x, y, heading, vx, vy)} of a frame's annotations, moved to the global
    frame here by hand (the reader keeps them in the ego frame)."""
    x0, y0, h = scene_frame.ego.pose
    c, s = np.cos(h), np.sin(h)
    anns = scene_frame.annotations
    out = {}
    for token, box, v in zip(anns.track_tokens, anns.boxes, anns.velocity_3d, strict=True):
        heading = np.arctan2(np.sin(box[6] + h), np.cos(box[6] + h))
        out[token] = (x0 + c * box[0] - s * box[1], y0 + s * box[0] + c * box[1], heading,
                      c * v[0] - s * v[1], s * v[0] + c * v[1])  # fmt: skip
    return out


@numpy_1_names
def test_world_follow_ups_load_into_nuplan_with_the_branchs_next_frames(
    followup_world: Workspace, monkeypatch: pytest.MonkeyPatch
) -> None:
    """syn_prev's window ends one frame before syn_now's on the same branch, so syn_prev's
    extended frame 0 is syn_now's last frame, which our reader rebuilds from `frames`."""
    _, _, pairs = load_split("navhard", followup_world).reactive_all_mapping[0]
    scenes = {s.token: s for s in load_scenes(followup_world, "navhard", progress=False)}
    folder = followup_world.synthetic_scenes_dir("navhard_two_stage")
    install_fake_nuplan(monkeypatch)
    for syn_now, syn_prev in pairs:
        data = pickle.loads((folder / f"{syn_prev}.pkl").read_bytes())
        assert len(data["extended_detections_tracks"]) == EXTENDED_FRAMES
        last = scenes[syn_now].frames[-1]
        expected = _expected_global(last)
        objects = data["extended_detections_tracks"][0].tracked_objects.tracked_objects
        assert len(objects) == len(expected) > 0
        for obj in objects:
            x, y, heading, vx, vy = expected[obj.track_token]
            c = obj.box.center
            turn = np.arctan2(np.sin(c.heading - heading), np.cos(c.heading - heading))
            np.testing.assert_allclose([c.x, c.y, turn], [x, y, 0.0], atol=1e-6)
            np.testing.assert_allclose([obj.velocity.x, obj.velocity.y], [vx, vy], atol=1e-6)
            assert obj.metadata.timestamp_us == last.timestamp
        lights = data["extended_traffic_light_data"][0].traffic_lights
        assert [(x.lane_connector_id, x.status == 2) for x in lights] == list(last.traffic_lights)
