"""Traffic-light cycles: opposite approaches share a phase, then an all-vehicle-red walk phase.

Per phase: green, yellow, then an all-red gap before the next phase's green, so a vehicle
that entered on green or yellow clears the box before crossing traffic moves. Left turns in a
shared phase yield to oncoming traffic (traffic/junctions.py `may_enter`). Pedestrians cross
every arm of the junction during the walk phase ("Barnes dance"), when all vehicles are stopped.
A light is red for a connector whenever its approach is not green or yellow (navsim reads only
RED / GREEN: yellow is logged as not red).

The sensors see the lights: every signalised approach has a far-side signal head (a pole on the
far right corner of the junction, a housing facing the approach, three lamps of which the one
of the frame's state is lit), built per map by `signal_heads` and posed per frame by
`signal_boxes` as boxes the camera and LiDAR draw like any object.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from flowdrive_pipeline.synth.map.roads import ARM_VECTORS, JUNCTION_HALF, KERB_HALF, RoadNetwork

GREEN_S = 24.0
YELLOW_S = 3.0
ALL_RED_S = 1.5
WALK_S = 12.0
APPROACH_S = GREEN_S + YELLOW_S + ALL_RED_S


@dataclass(frozen=True)
class SignalPlan:
    """The fixed-time plan of one junction; `offset` shifts the cycle (random per log)."""

    phases: tuple[tuple[int, ...], ...]  # approach arms green together, in phase order
    offset: float

    @property
    def cycle(self) -> float:
        return len(self.phases) * APPROACH_S + WALK_S

    def _phase_time(self, t: float) -> tuple[int, float]:
        """(phase index, seconds into it); index len(arms) is the walk phase."""
        tc = (t + self.offset) % self.cycle
        k = min(int(tc // APPROACH_S), len(self.phases))
        return k, tc - k * APPROACH_S

    def is_red(self, arm: int, t: float) -> bool:
        k, into = self._phase_time(t)
        return not (k < len(self.phases) and arm in self.phases[k] and into < GREEN_S + YELLOW_S)

    def state(self, arm: int, t: float) -> str:
        """The approach's lamp: "green", "yellow" or "red" (one of `LAMP_STATES`)."""
        k, into = self._phase_time(t)
        if k < len(self.phases) and arm in self.phases[k]:
            if into < GREEN_S:
                return "green"
            if into < GREEN_S + YELLOW_S:
                return "yellow"
        return "red"

    def time_to_red(self, arm: int, t: float) -> float:
        """Seconds until the approach turns red (0 when it is red now)."""
        k, into = self._phase_time(t)
        if k < len(self.phases) and arm in self.phases[k] and into < GREEN_S + YELLOW_S:
            return GREEN_S + YELLOW_S - into
        return 0.0

    def walk_remaining(self, t: float) -> float:
        """Seconds left in the walk phase (0 outside it)."""
        k, into = self._phase_time(t)
        return WALK_S - into if k == len(self.phases) else 0.0


def signal_plans(arms_per_junction: list[list[int]], rng: np.random.Generator) -> list[SignalPlan]:
    """One plan per junction: east-west and north-south phases, random order and offset."""
    plans = []
    for arms in arms_per_junction:
        phases = [
            p
            for p in (tuple(a for a in arms if a % 2 == 0), tuple(a for a in arms if a % 2 == 1))
            if p
        ]
        if rng.random() < 0.5:
            phases.reverse()
        plan = SignalPlan(tuple(phases), 0.0)
        plans.append(SignalPlan(plan.phases, float(rng.uniform(0.0, plan.cycle))))
    return plans


LAMP_STATES = ("red", "yellow", "green")  # top to bottom in the housing (MUTCD 4D.10 order)
POLE_NAME = "signal_pole"
HEAD_NAMES = {state: f"signal_head_{state}" for state in LAMP_STATES}  # the box class per state
POLE_SIZE = (0.22, 0.22, 4.8)  # m: length, width, height
HEAD_SIZE = (0.35, 0.5, 1.25)  # m: depth, width, height (three 12-inch lenses)
HEAD_CENTRE_Z = 4.1  # m above the ground: the housing spans 3.5-4.7 m
FAR_SIDE_GAP = 1.5  # m beyond the junction box edge
KERB_GAP = 1.0  # m beyond the kerb line, on the sidewalk


@dataclass(frozen=True)
class SignalHead:
    """The far-side head of one approach (junction, arm); boxes x, y, z, l, w, h, yaw (global)."""

    junction: int
    arm: int
    pole: np.ndarray  # (7,)
    head: np.ndarray  # (7,) yaw points its +x face (the lamps) back at the approach


def signal_heads(network: RoadNetwork) -> list[SignalHead]:
    """One head per approach arm with incoming lanes, on the far right corner of its junction.

    The approach drives along -ARM_VECTORS[arm] into the junction; the pole stands
    FAR_SIDE_GAP past the junction box and KERB_GAP beyond the kerb line on the right (on the
    sidewalk), where a driver stopped at the line sees it ahead (a far-side mount, MUTCD 4D.13).
    """
    heads = []
    for junction in network.junctions:
        for arm in sorted(junction.incoming):
            forward = -ARM_VECTORS[arm]  # (2,) direction of travel
            right = np.array([forward[1], -forward[0]])
            xy = (junction.centre + (JUNCTION_HALF + FAR_SIDE_GAP) * forward
                  + (KERB_HALF + KERB_GAP) * right)
            yaw = float(np.arctan2(forward[1], forward[0]))
            pole = np.array([*xy, POLE_SIZE[2] / 2, *POLE_SIZE, yaw])
            head_xy = xy - (POLE_SIZE[0] + HEAD_SIZE[0]) / 2 * forward  # in front of the pole
            head = np.array([*head_xy, HEAD_CENTRE_Z, *HEAD_SIZE, yaw + np.pi])
            heads.append(SignalHead(junction.index, arm, pole, head))
    return heads


def signal_boxes(heads: list[SignalHead],
                 states: Mapping[tuple[int, int], str]) -> tuple[np.ndarray, list[str]]:
    """Boxes (2S, 7) and class names of the heads of signalised approaches in this frame.

    `states` maps (junction, arm) -> lamp state; heads of approaches without a state (not
    signalised) are left out. Each head gives its pole and its housing named by the lit lamp.
    """
    boxes, names = [], []
    for head in heads:
        state = states.get((head.junction, head.arm))
        if state is None:
            continue
        boxes += [head.pole, head.head]
        names += [POLE_NAME, HEAD_NAMES[state]]
    return (np.stack(boxes) if boxes else np.zeros((0, 7))), names
