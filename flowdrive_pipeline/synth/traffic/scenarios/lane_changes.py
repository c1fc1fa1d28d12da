"""Traffic changing lanes: at random, and to get past a vehicle that will not move."""

from __future__ import annotations

import numpy as np

from flowdrive_pipeline.synth.traffic.fleet import DT, immovable, start_lane_change, station_on
from flowdrive_pipeline.synth.traffic.following import lane_change_safe
from flowdrive_pipeline.synth.traffic.scenarios.state import SimState, free_to_manoeuvre


def traffic_lane_changes(sim: SimState, occupied: dict, gaps: np.ndarray, lead: np.ndarray) -> None:
    """Traffic changes lanes at random, and to get past a vehicle that will not move."""
    fleet, network = sim.fleet, sim.network
    still = immovable(fleet, sim.t)
    whim = sim.rng.random(len(fleet)) < sim.rates.traffic_lane_changes * DT / 60.0
    for i in range(1, len(fleet)):
        blocked = bool(lead[i] >= 0 and still[lead[i]] and gaps[i] < 40.0)
        if not (blocked or whim[i]) or not free_to_manoeuvre(fleet, i):
            continue
        if not blocked and i in sim.helper.values():
            continue  # a car placed for a scenario keeps its lane
        if fleet.hold_until[i] > sim.t:
            continue
        lane = network.segments[int(fleet.seg[i])]
        targets = [f for f in (lane.left, lane.right) if f is not None]
        v = float(fleet.v[i])
        if lane.is_connector or not targets or (not blocked and v < 4.0):
            continue
        length = max(12.0, 3.5 * v) if blocked else max(30.0, 3.0 * v)
        if lane.stop_s - fleet.s[i] < length + 10.0 or (blocked and gaps[i] < 0.75 * length):
            continue
        target = targets[int(sim.rng.integers(len(targets)))]
        if _blocked_ahead(sim, i, target, still):
            continue
        if lane_change_safe(fleet, i, target, network, occupied):
            start_lane_change(fleet, i, target, network, length)


def _blocked_ahead(sim: SimState, i: int, lane: int, still: np.ndarray) -> bool:
    """A vehicle that will not move stands on `lane` ahead of vehicle i. Changing into such a
    lane ends behind it: at standstill a lane change does not end, and a car stuck halfway
    held up the lane it came from for the rest of the log (builder 12)."""
    fleet, network = sim.fleet, sim.network
    s_i = station_on(network, float(fleet.s[i]), int(fleet.seg[i]), lane)
    ahead = still & (fleet.seg == lane) & (fleet.s > s_i) & ~fleet.parked
    return bool(ahead.any())
