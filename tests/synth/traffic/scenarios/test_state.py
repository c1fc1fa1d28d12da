"""Shared scenario mechanics with known answers: stopping and accelerating distances, the rates'
validation."""

from __future__ import annotations

import pytest

from flowdrive_pipeline.errors import ConfigError
from flowdrive_pipeline.synth.traffic.scenarios.jaywalkers import _accelerated
from flowdrive_pipeline.synth.traffic.scenarios.state import ScenarioRates, ego_stop_distance


def test_stopping_and_accelerating_distances() -> None:
    assert ego_stop_distance(0.0) == 0.0
    for v in (3.0, 8.0, 13.0):
        pure = v * v / (2 * 3.0)  # at the 3 m/s^2 plateau from the first instant
        assert pure < ego_stop_distance(v) < pure + 1.3 * v  # plus the jerk-limited ramp
    assert _accelerated(0.0, 2.0) == pytest.approx((0.5 * 1.2 * 4.0, 2.4))
    distance, v = _accelerated(13.0, 2.0)  # near the limit: capped at 13.4 m/s
    assert v == pytest.approx(13.4) and distance < 13.4 * 2.0


def test_rates_are_validated() -> None:
    ScenarioRates().validate()
    with pytest.raises(ConfigError, match="cut_in"):
        ScenarioRates(cut_in=-1.0).validate()
    with pytest.raises(ConfigError, match="occluded_share"):
        ScenarioRates(occluded_share=1.5).validate()
    with pytest.raises(ConfigError, match="red_start"):
        ScenarioRates(red_start=2.0).validate()
