"""navsim's IDM step (metric_cache/idm.py) against numbers recorded from navsim v2.2's own
`BatchIDMPolicy.propagate` (speed limit 13.4 m/s, dt 0.1 s; run outside the project)."""

import numpy as np

from flowdrive_pipeline.metric_cache.idm import (
    IDMParameters,
    LeadingAgent,
    idm_step,
    target_velocities,
)

# (progress, velocity) before, leader (progress, velocity, rear length), navsim's result
CASES = [
    ((10.0, 8.0), (30.0, 5.0, 0.0), (10.8, 7.7)),  # close slower leader: clipped at -3
    ((10.0, 8.0), (10.5, 0.0, 0.0), (10.8, 7.7)),  # gap 0.5 < min gap: clamp, clipped
    ((3.0, 0.0), (100.0, 0.0, 2.588), (3.0, 0.14998317183104745)),  # free start
    ((50.0, 12.0), (60.0, 3.0, 0.0), (51.2, 11.7)),
    ((0.0, 13.4), (0.0, 0.0, 0.0), (1.34, 13.1)),  # the zero leader of step 1
]


def test_idm_step_matches_navsim_batch_idm_policy() -> None:
    before = np.array([c[0] for c in CASES])
    lead = np.array([c[1] for c in CASES])
    expected = np.array([c[2] for c in CASES])
    progress, velocity = idm_step(
        before[:, 0],
        before[:, 1],
        LeadingAgent(lead[:, 0], lead[:, 1], lead[:, 2]),
        target_velocities(13.4),
        IDMParameters(),
        0.1,
    )
    np.testing.assert_array_equal(progress, expected[:, 0])
    np.testing.assert_allclose(velocity, expected[:, 1], rtol=0, atol=1e-15)


def test_exponent_ten_and_explicit_euler() -> None:
    """At 90 % of the target speed in free road, exponent 10 leaves 1 - 0.9**10 of accel_max
    (exponent 4 would leave 1 - 0.9**4); progress advances with the old speed."""
    far = LeadingAgent(np.array([1e9]), np.array([0.0]), np.array([0.0]))
    params = IDMParameters(min_gap=0.0, headway_time=0.0)
    start, speed, target = np.array([0.0]), np.array([9.0]), np.array([10.0])
    progress, velocity = idm_step(start, speed, far, target, params, 1.0)
    assert progress[0] == 9.0
    assert np.isclose(velocity[0] - 9.0, 1.5 * (1 - 0.9**10))


def test_fallback_target_without_speed_limit() -> None:
    np.testing.assert_allclose(target_velocities(None), [3.0, 6.0, 9.0, 12.0, 15.0])
