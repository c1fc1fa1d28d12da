"""A traffic `Fleet` built from lanes, positions and speeds (IDM parameters as the world's
defaults), a road with two lanes per direction, and a scenario director state over a fleet:
shared by the traffic and scenario tests."""

from __future__ import annotations

import numpy as np

from flowdrive_pipeline.synth.map.town import build_network
from flowdrive_pipeline.synth.traffic.fleet import Fleet
from flowdrive_pipeline.synth.traffic.scenarios.state import SimState

NETWORK = build_network("sg-one-north")
INNER = next(s for s in NETWORK.lanes if s.right is not None and s.line.length > 150.0)
OUTER = NETWORK.segments[INNER.right]


def make_fleet(lanes: list[int], s: list[float], v: list[float]) -> Fleet:
    n = len(lanes)
    ones = np.ones(n)
    return Fleet(
        np.array(lanes),
        np.array(s),
        np.array(v),
        np.zeros(n),
        4.0 * ones,
        2.0 * ones,
        1.5 * ones,
        2.0 * ones,
        2.0 * ones,
        [[] for _ in range(n)],
    )


def sim_with(fleet: Fleet, t: float = 10.0) -> SimState:
    """A director state over a hand-built fleet on NETWORK, at time t."""
    from flowdrive_pipeline.synth.traffic.world import start_world

    world = start_world(NETWORK, np.random.default_rng(0))
    world.fleet = world.scenarios.fleet = fleet
    world.scenarios.t = t
    return world.scenarios
