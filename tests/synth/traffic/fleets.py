"""A traffic `Fleet` built from lanes, positions and speeds, shared by the traffic and scenario
tests (IDM parameters as the world's defaults)."""

from __future__ import annotations

import numpy as np

from flowdrive_pipeline.synth.traffic.fleet import Fleet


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
