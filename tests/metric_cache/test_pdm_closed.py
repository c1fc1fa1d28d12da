"""navsim-exact PDM-Closed proposals (metric_cache/pdm_closed.py) on a hand-built scene.

The numbers are navsim v2.2's own: its `PDMObservation.update` + `PDMProposalManager` +
`PDMGenerator.generate_proposals` (with nuplan-devkit, run unchanged outside this project) on
exactly this input: a straight lane into a left arc, an ego at 12 m/s, a slower leader, a
reversing car, a crossing pedestrian, a cone, a car overlapping the ego at t = 0 (ignored), a
bicycle, a far car (beyond 100 m) and a red on-route connector on the arc.
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from flowdrive_pipeline.errors import ConfigError
from flowdrive_pipeline.metric_cache.builder import build_metric_cache
from flowdrive_pipeline.metric_cache.idm import target_velocities
from flowdrive_pipeline.metric_cache.pdm_closed import LATERAL_OFFSETS, unroll_proposals
from flowdrive_pipeline.metric_cache.pdm_observation import Detections, ForecastObservation
from flowdrive_pipeline.metric_cache.pdm_path import PDMPath
from tests.worlds.straight_road import SceneSpec, make_scene


def _lane(points: np.ndarray) -> np.ndarray:
    step = np.diff(points, axis=0)
    heading = np.arctan2(step[:, 1], step[:, 0])
    return np.column_stack([points, np.append(heading, heading[-1])])


def _discrete_centerline() -> np.ndarray:
    """Three lanes' baselines, shared end points repeated, nuplan vertex headings."""
    straight = _lane(np.column_stack([np.arange(0.0, 40.5, 1.0), np.zeros(41)]))
    ang = np.linspace(0, np.pi / 3, 30)
    arc = _lane(np.column_stack([40 + 40 * np.sin(ang), 40 - 40 * np.cos(ang)]))
    direction = np.array([np.cos(np.pi / 3), np.sin(np.pi / 3)])
    exit_lane = _lane(arc[-1, :2] + np.arange(0, 60.5, 2.0)[:, None] * direction)
    return np.concatenate([straight, arc, exit_lane])


EGO = np.array([22.3, 0.4, 0.05, 12.0, 0.1, 0.3, 0.0])
OBJECTS = [  # gt name, x, y, heading, length, width, vx, vy (global)
    ("vehicle", 33.0, 0.2, 0.0, 4.5, 1.9, 8.0, 0.0),
    ("vehicle", 28.0, 2.4, np.pi, 4.6, 2.0, 3.0, 0.0),
    ("pedestrian", 36.0, -3.0, np.pi / 2, 0.6, 0.6, 0.0, 1.4),
    ("traffic_cone", 29.0, 1.1, 0.0, 0.4, 0.4, 0.0, 0.0),
    ("vehicle", 23.0, -1.6, 0.0, 4.4, 1.8, 9.0, 0.0),
    ("bicycle", 50.0, 12.0, 1.0, 1.8, 0.6, 5.0, 5.0),
    ("vehicle", 300.0, 0.0, 0.0, 4.5, 1.9, 0.0, 0.0),
]
RED_LIGHT = shapely.Polygon([(44.0, 1.0), (48.0, 1.5), (47.0, 6.5), (43.0, 6.0)])
# navsim: (x, y) of each of the 15 proposals (path-major: centre, -1 m, +1 m) at 2 s and 4 s
NAVSIM_PROPOSALS = [
    (40.59990220633877, 0.010832489550336439, 47.306743254145076, 0.6751353873082476),
    (40.59990220633877, 0.010832489550336439, 47.308400523240884, 0.6754689286448184),
    (40.59990220633877, 0.010832489550336439, 47.308402133799824, 0.6754692527852875),
    (40.59990220633877, 0.010832489550336439, 47.30840216062201, 0.6754692581835103),
    (40.59990220633877, 0.010832489550336439, 47.30840216205073, 0.6754692584710549),
    (40.59989973046415, -0.989074271712017, 47.91370772998406, -0.2225143835050935),
    (40.59989973046415, -0.989074271712017, 50.34537327114292, 0.32819652564121127),
    (40.59989973046415, -0.989074271712017, 50.75805189984483, 0.44297193726129586),
    (40.59989973046415, -0.989074271712017, 50.76843248683757, 0.4458590170906954),
    (40.59989973046415, -0.989074271712017, 50.76899138191551, 0.4460144586574789),
    (40.563800916275945, 1.0100741804147944, 47.66980832533257, 1.7679278555203433),
    (40.563800916275945, 1.0100741804147944, 47.75461368223803, 1.784954903921745),
    (40.563800916275945, 1.0100741804147944, 47.75473336629709, 1.7849789338455702),
    (40.563800916275945, 1.0100741804147944, 47.7547353605175, 1.7849793342411204),
    (40.563800916275945, 1.0100741804147944, 47.75473546674363, 1.7849793555689881),
]


def _forecast() -> ForecastObservation:
    detections = Detections(
        boxes=np.array([o[1:6] for o in OBJECTS]),
        velocity=np.array([o[6:8] for o in OBJECTS]),
        names=np.array([o[0] for o in OBJECTS]),
    )
    return ForecastObservation.from_detections(detections, EGO[:3], np.array([RED_LIGHT]))


def test_forecast_keeps_navsims_objects_and_ignores_the_overlap() -> None:
    forecast = _forecast()
    assert len(forecast.boxes) == 6  # the far car is dropped
    assert forecast.boxes[0, 0] == 29.0  # static objects first
    # navsim's collided_track_ids: the car overlapping the ego, and the reversing car whose
    # box touches the ego's front-left corner
    assert forecast.collided.sum() == 2 and not forecast.red_collided.any()
    reversing = np.flatnonzero(forecast.boxes[:, 2] == np.pi)[0]
    np.testing.assert_allclose(forecast.dxy[reversing], [3.0, 0.0], atol=1e-12)  # not flipped


def test_proposals_match_navsims_generator() -> None:
    path = PDMPath(_discrete_centerline())
    paths = [path] + [path.parallel(offset) for offset in LATERAL_OFFSETS]
    forecast = _forecast()
    poses = np.concatenate(
        [unroll_proposals(p, EGO, target_velocities(13.4), forecast) for p in paths]
    )
    assert poses.shape == (15, 41, 3)
    expected = np.asarray(NAVSIM_PROPOSALS)
    np.testing.assert_allclose(poses[:, 20, :2], expected[:, :2], rtol=0, atol=1e-9)
    np.testing.assert_allclose(poses[:, 40, :2], expected[:, 2:], rtol=0, atol=1e-9)
    # the red light on the arc stops every centre-line proposal short of it
    assert poses[:5, 40, 0].max() < 47.4


def test_both_references_build_and_an_unknown_one_is_refused(road) -> None:
    """A free straight road: both variants drive ahead; navsim's first step moves at the
    initial speed (explicit Euler)."""
    scene = make_scene(SceneSpec(x=5.0, y=1.75, speed=8.0))
    navsim = build_metric_cache(scene, road)
    ours = build_metric_cache(scene, road, reference="ours")
    assert navsim.pdm_trajectory[-1, 0] > 30.0 and ours.pdm_trajectory[-1, 0] > 30.0
    step1 = np.hypot(*(navsim.pdm_trajectory[1, :2] - navsim.pdm_trajectory[0, :2]))
    assert step1 == pytest.approx(0.8, abs=1e-6)  # explicit Euler: 8 m/s x 0.1 s
    with pytest.raises(ConfigError, match="reference"):
        build_metric_cache(scene, road, reference="bogus")
