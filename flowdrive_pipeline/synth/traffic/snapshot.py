"""What a log frame records of the world: every agent's box, class, velocity and track id (cone
zones as their cones and barrier), and the lights and signal heads' states."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flowdrive_pipeline.synth.map.roads import RoadNetwork
from flowdrive_pipeline.synth.map.signals import SignalPlan
from flowdrive_pipeline.synth.traffic.agents import (
    PEDESTRIAN_SIZE,
    STATIC_SIZES,
    Pedestrians,
    StaticObjects,
)
from flowdrive_pipeline.synth.traffic.fleet import Fleet


@dataclass
class Snapshot:
    """Agents and lights at one 2 Hz frame (global frame)."""

    boxes: np.ndarray  # (N, 7) x, y, z, l, w, h, yaw
    names: list[str]
    velocities: np.ndarray  # (N, 2)
    track_ids: list[int]  # stable per agent
    lights: list[tuple[int, bool]]
    # (junction, approach arm) -> "green" / "yellow" / "red": what the signal heads show
    signal_states: dict[tuple[int, int], str] = field(default_factory=dict)


PEDESTRIAN_TRACKS = 100_001  # track ids: vehicles 1.., pedestrians, statics, cones of zones
STATIC_TRACKS = 200_001
CONE_TRACKS = 300_001


def cone_zone_boxes(pose: np.ndarray, length: float, width: float) -> np.ndarray:
    """(11, 7) a lane closure: a barrier across its upstream end, cones along both edges."""
    h = pose[2]
    along, across = np.array([np.cos(h), np.sin(h)]), np.array([-np.sin(h), np.cos(h)])
    rows = []
    for x in np.linspace(-length / 2 + 1.0, length / 2, 5):
        for y in (-width / 2 + 0.2, width / 2 - 0.2):
            xy = pose[:2] + x * along + y * across
            rows.append(
                [*xy, STATIC_SIZES["traffic_cone"][2] / 2, *STATIC_SIZES["traffic_cone"], h]
            )
    xy = pose[:2] - (length / 2 - 0.3) * along
    rows.append([*xy, STATIC_SIZES["barrier"][2] / 2, *STATIC_SIZES["barrier"], h])
    return np.array(rows)


def snapshot(
    fleet: Fleet,
    poses: np.ndarray,
    peds: Pedestrians,
    statics: StaticObjects,
    network: RoadNetwork,
    plans: list[SignalPlan],
    t: float,
) -> Snapshot:
    cars = np.flatnonzero(fleet.kind == 0)[1:]  # the ego (0) is no agent
    veh = np.column_stack(
        [
            poses[cars, :2],
            fleet.height[cars] / 2,
            fleet.length[cars],
            fleet.width[cars],
            fleet.height[cars],
            poses[cars, 2],
        ]
    )
    veh_vel = fleet.v[cars, None] * np.stack([np.cos(poses[cars, 2]), np.sin(poses[cars, 2])], -1)
    pp = peds.poses()
    ped = np.column_stack(
        [
            pp[:, :2],
            np.full(len(pp), PEDESTRIAN_SIZE[2] / 2),
            np.tile(PEDESTRIAN_SIZE, (len(pp), 1)),
            pp[:, 2],
        ]
    )
    zones = [
        cone_zone_boxes(poses[i], fleet.length[i], fleet.width[i])
        for i in np.flatnonzero(fleet.kind == 1)
    ]
    zone_boxes = np.concatenate(zones) if zones else np.zeros((0, 7))
    zone_names = [("traffic_cone" if b[3] < 0.5 else "barrier") for b in zone_boxes]
    zone_ids = [CONE_TRACKS + 16 * i + m for i, z in enumerate(zones) for m in range(len(z))]
    boxes = np.concatenate([veh, ped.reshape(-1, 7), statics.boxes, zone_boxes])
    velocities = np.concatenate(
        [
            veh_vel,
            peds.velocities().reshape(-1, 2),
            np.zeros((len(statics.boxes) + len(zone_boxes), 2)),
        ]
    )
    names = ["vehicle"] * len(cars) + ["pedestrian"] * len(pp) + list(statics.names) + zone_names
    track_ids = (
        [int(i) for i in cars]
        + [PEDESTRIAN_TRACKS + k for k in range(len(pp))]
        + [STATIC_TRACKS + k for k in range(len(statics.boxes))]
        + zone_ids
    )
    lights = [(c.fid, plans[c.junction].is_red(c.arm, t)) for c in network.connectors]
    states = {(j.index, arm): plans[j.index].state(arm, t) for j in network.junctions
              for arm in j.incoming}
    return Snapshot(boxes, names, velocities, track_ids, lights, states)
