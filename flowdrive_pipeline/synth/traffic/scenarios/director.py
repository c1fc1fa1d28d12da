"""The director: arms each kind at its rate, places and triggers it, and lets go of its helpers.

    sim = SimState(network, fleet, peds, statics, expert, plans, ScenarioRates(), rng)
    direct_scenarios(sim, poses, occupied)      # every 10 Hz step, before the accelerations
"""

from __future__ import annotations

import numpy as np

from flowdrive_pipeline.geometry import global_to_local
from flowdrive_pipeline.synth.traffic.fleet import DT
from flowdrive_pipeline.synth.traffic.scenarios.jaywalkers import place_jaywalker, step_jaywalkers
from flowdrive_pipeline.synth.traffic.scenarios.leaders import (
    place_slow_car,
    try_cut_in,
    try_lead_brake,
)
from flowdrive_pipeline.synth.traffic.scenarios.left_turns import serve_left_turn
from flowdrive_pipeline.synth.traffic.scenarios.obstacles import (
    place_blockage,
    place_parked_exit,
    release_exits,
)
from flowdrive_pipeline.synth.traffic.scenarios.state import SimState

START_MINUTES = 0.5  # the start places each kind with probability rate x this
ARM_TIMEOUT = 30.0  # s an armed cut-in / lead brake waits for its moment
COOLDOWN = 6.0  # s between two scenarios of one kind
HELPER_REACH = 100.0  # m ahead of the ego beyond which a slow car placed for a scenario is let go

START_SHARE = 0.8  # logs that start with a cut-in or lead-brake car near the ego
KINDS = ("cut_in", "lead_brake", "jaywalker", "blocked_lane", "carpark_exit")


PLACE = {
    "jaywalker": lambda sim, occ: place_jaywalker(sim),
    "blocked_lane": place_blockage,
    "carpark_exit": lambda sim, occ: place_parked_exit(sim),
}
TRIGGER = {"cut_in": try_cut_in, "lead_brake": try_lead_brake}


def _arm(sim: SimState) -> None:
    if sim.t == 0.0:  # a slow car next to or ahead of the ego from the start (unlogged warm-up)
        rates = np.array([sim.rates.cut_in, sim.rates.lead_brake])
        if rates.sum() > 0 and sim.rng.random() < START_SHARE:
            sim.armed[str(sim.rng.choice(["cut_in", "lead_brake"], p=rates / rates.sum()))] = 0.0
        for kind in PLACE:
            if sim.rng.random() < getattr(sim.rates, kind) * START_MINUTES:
                sim.armed[kind] = 0.0
    for kind in KINDS:
        rate = getattr(sim.rates, kind)
        if kind in sim.armed or sim.t < sim.next_arm.get(kind, 0.0):
            continue
        if sim.rng.random() < rate * DT / 60.0:
            sim.armed[kind] = sim.t


def _done(sim: SimState, kind: str, outcome: str) -> None:
    sim.count(f"{kind}:{outcome}")
    sim.armed.pop(kind, None)
    sim.next_arm[kind] = sim.t + COOLDOWN
    _release_helper(sim, kind)


def _release_helper(sim: SimState, kind: str) -> None:
    helper = sim.helper.pop(kind, -1)
    if helper >= 0:
        sim.fleet.v0_scale[helper] = 1.0


def _helper_in_play(sim: SimState, poses: np.ndarray, kind: str) -> bool:
    """The slow car placed for `kind` can still serve it: not behind the ego, within
    HELPER_REACH m of it, and, for a cut-in, not in the ego's lane (judged off junctions, where
    headings turn). One that drove off while the ego waited at a red, or that the ego passed,
    kept the scenario from placing another until it timed out, mostly after the log's end (17
    of 31 cut-ins on a 40-log world, builder 12)."""
    helper, fleet = sim.helper[kind], sim.fleet
    if helper >= len(poses) or sim.network.segments[int(fleet.seg[0])].is_connector:
        return True  # placed this step / the ego is turning
    if kind == "cut_in" and int(fleet.seg[helper]) == int(fleet.seg[0]):
        return False
    x, y = global_to_local(poses[helper : helper + 1, :2], poses[0])[0]
    return x > -10.0 and float(np.hypot(x, y)) < HELPER_REACH


def direct_scenarios(sim: SimState, poses: np.ndarray, occupied: dict) -> None:
    """Move jaywalkers and parked cars, then arm, place and trigger scenarios for this step
    (vehicles added now get poses from the next step on)."""
    step_jaywalkers(sim, poses)
    release_exits(sim, poses, occupied)
    _arm(sim)
    for kind in list(sim.armed):
        if kind in PLACE:
            if PLACE[kind](sim, occupied):
                _done(sim, kind, "placed")
            continue
        if sim.t >= sim.active_from and TRIGGER[kind](sim, occupied):
            _done(sim, kind, "done")
        elif sim.t - max(sim.armed[kind], sim.active_from) > ARM_TIMEOUT:
            _done(sim, kind, "timeout")
        elif kind in sim.helper and not _helper_in_play(sim, poses, kind):
            _release_helper(sim, kind)
            sim.count(f"{kind}:let_go")
        elif kind not in sim.helper:
            helper = place_slow_car(sim, occupied, neighbour=kind == "cut_in")
            if helper >= 0:
                sim.helper[kind] = helper
                sim.count(f"{kind}:slow_car")
    serve_left_turn(sim, occupied)
