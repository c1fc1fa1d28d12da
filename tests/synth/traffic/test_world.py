"""The 10 Hz loop: what one planning step lets the expert do while scenarios are being set up."""

from __future__ import annotations

import numpy as np
import pytest

from tests.synth.traffic.fleets import INNER, NETWORK, make_fleet


@pytest.mark.parametrize("armed, overtakes", [((), True), (("cut_in",), True),
                                              (("lead_brake",), False)])
def test_the_ego_overtakes_unless_a_lead_brake_is_being_set_up(
    armed: tuple[str, ...], overtakes: bool
) -> None:
    """Behind a slow leader (4 m/s, 21 m ahead) the ego asks for the other lane, also while a
    cut-in is armed; not while a lead brake is, whose leader is the car to brake."""
    from flowdrive_pipeline.synth.traffic import expert as ex
    from flowdrive_pipeline.synth.traffic.scenarios.director import KINDS
    from flowdrive_pipeline.synth.traffic.world import plan_step, start_world

    world = start_world(NETWORK, np.random.default_rng(0))
    fleet = make_fleet([INNER.fid, INNER.fid], [40.0, 65.0], [12.0, 4.0])
    world.fleet = world.scenarios.fleet = fleet
    world.v0_cache = np.full(2, np.nan)
    world.scenarios.armed = {kind: 0.0 for kind in armed}
    world.scenarios.next_arm = dict.fromkeys(KINDS, np.inf)  # nothing else armed meanwhile
    expert = world.expert = world.scenarios.expert = ex.Expert(np.random.default_rng(0))
    straight = next(c for c in INNER.successors if NETWORK.segments[c].turn == "straight")
    expert.seen_lane, expert.target_connector = INNER.fid, straight
    fleet.plan[0] = ex.plan_from(NETWORK, straight, expert.rng)
    plan_step(world, NETWORK, 100)
    assert (expert.overtook_from == INNER.fid) == overtakes
