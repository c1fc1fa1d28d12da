"""The fleet's plans: the turns traffic chooses at junctions."""

from __future__ import annotations

import pytest

from flowdrive_pipeline.synth.map.town import build_network
from flowdrive_pipeline.synth.traffic.fleet import TURN_WEIGHTS, choose_successor


def test_traffic_mostly_goes_straight() -> None:
    import numpy as np

    network = build_network("us-nv-las-vegas-strip")
    lane = next(
        l
        for l in network.lanes
        if {network.segments[c].turn for c in l.successors} == {"straight", "left"}
    )
    rng = np.random.default_rng(0)
    picks = [
        network.segments[choose_successor(network, lane.fid, rng)].turn for _ in range(2000)
    ]
    share = picks.count("straight") / len(picks)
    weights = TURN_WEIGHTS
    assert share == pytest.approx(
        weights["straight"] / (weights["straight"] + weights["left"]), abs=0.04
    )
