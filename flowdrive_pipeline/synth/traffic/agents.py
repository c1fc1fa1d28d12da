"""Pedestrians (sidewalk walkers and crosswalk crossers) and static kerb objects.

Crossers wait at a crosswalk end and cross only during their junction's walk phase, when every
vehicle approach is red, starting only if they can finish before it ends and no vehicle is on
the crosswalk. Walkers pace up and down a sidewalk. Parked cars, traffic cones and barriers
stand in the parking strips, outside the driving lanes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flowdrive_pipeline.synth.map.polyline import Polyline
from flowdrive_pipeline.synth.map.roads import RoadNetwork
from flowdrive_pipeline.synth.map.signals import SignalPlan

PEDESTRIAN_SIZE = (0.7, 0.7, 1.75)  # length, width, height (m)
WALKER = -1  # `Pedestrians.crosswalk` codes below 0: sidewalk walker,
JAYWALKER = -2  # a mid-block crosser (synth/traffic/scenarios/ decides when it walks),
CROSSED = -3  # a jaywalker standing on the far side
CAR_SIZE = (4.6, 1.9, 1.6)
STATIC_SIZES = {"traffic_cone": (0.4, 0.4, 0.7), "barrier": (0.6, 2.0, 1.0)}


@dataclass
class Pedestrians:
    lines: list[Polyline]  # walking line of each pedestrian
    crosswalk: np.ndarray  # (P,) junction index of a crosser, or WALKER / JAYWALKER / CROSSED
    s: np.ndarray  # (P,) station on the line
    direction: np.ndarray  # (P,) +1 / -1
    speed: np.ndarray  # (P,) walking speed
    walking: np.ndarray  # (P,) bool; crossers stand still while waiting
    wait: np.ndarray  # (P,) s a crosser still waits after arriving

    def __len__(self) -> int:
        return len(self.lines)

    def poses(self) -> np.ndarray:
        """(P, 3) x, y, heading."""
        out = np.zeros((len(self), 3))
        for k, line in enumerate(self.lines):
            out[k] = line.pose_at(self.s[k])
            if self.direction[k] < 0:
                out[k, 2] += np.pi
        return out

    def add(self, line: Polyline, code: int, speed: float) -> int:
        """Append a pedestrian standing at the start of `line`; its index."""
        self.lines.append(line)
        self.crosswalk = np.append(self.crosswalk, code)
        self.s = np.append(self.s, 0.0)
        self.direction = np.append(self.direction, 1.0)
        self.speed = np.append(self.speed, speed)
        self.walking = np.append(self.walking, False)
        self.wait = np.append(self.wait, 0.0)
        return len(self) - 1

    def velocities(self) -> np.ndarray:
        """(P, 2) global velocity."""
        heading = self.poses()[:, 2]
        v = self.speed * self.walking
        return np.stack([v * np.cos(heading), v * np.sin(heading)], -1)


def spawn_pedestrians(
    network: RoadNetwork, n_walkers: int, n_crossers: int, rng: np.random.Generator
) -> Pedestrians:
    walk_lines = [
        network.sidewalks[i] for i in rng.integers(len(network.sidewalks), size=n_walkers)
    ]
    cross_idx = rng.integers(len(network.crosswalk_lines), size=n_crossers)
    cross_lines = [network.crosswalk_lines[i][2] for i in cross_idx]
    lines = walk_lines + cross_lines
    n = len(lines)
    s = np.array(
        [rng.uniform(0, ln.length) for ln in walk_lines]
        + [ln.length * float(rng.integers(2)) for ln in cross_lines]
    )
    direction = np.where(rng.random(n) < 0.5, 1.0, -1.0)
    direction[n_walkers:] = np.where(s[n_walkers:] > 0, -1.0, 1.0)
    junction = np.concatenate(
        [np.full(n_walkers, WALKER), [network.crosswalk_lines[i][0] for i in cross_idx]]
    )
    walking = np.arange(n) < n_walkers
    return Pedestrians(
        lines,
        junction.astype(np.int64),
        s,
        direction,
        rng.uniform(1.6, 2.0, n),
        walking,
        rng.uniform(0.0, 20.0, n),
    )


def step_pedestrians(
    peds: Pedestrians,
    plans: list[SignalPlan],
    t: float,
    dt: float,
    vehicle_xy: np.ndarray,
    rng: np.random.Generator,
) -> None:
    """Walk; walkers turn at sidewalk ends, crossers start only in a safe walk phase."""
    peds.s = peds.s + peds.direction * peds.speed * dt * peds.walking
    for k in range(len(peds)):
        length = peds.lines[k].length
        at_end = peds.s[k] >= length or peds.s[k] <= 0.0
        if peds.crosswalk[k] < WALKER:  # jaywalkers: stop on the far side
            if at_end and peds.walking[k]:
                peds.s[k] = float(np.clip(peds.s[k], 0.0, length))
                peds.walking[k], peds.crosswalk[k] = False, CROSSED
            continue
        if peds.crosswalk[k] < 0:
            if at_end:
                peds.direction[k] *= -1.0
                peds.s[k] = float(np.clip(peds.s[k], 0.0, length))
            continue
        if peds.walking[k] and at_end:  # arrived: stand and wait a while
            peds.s[k] = float(np.clip(peds.s[k], 0.0, length))
            peds.walking[k] = False
            peds.direction[k] *= -1.0
            peds.wait[k] = rng.uniform(5.0, 40.0)
        elif not peds.walking[k]:
            peds.wait[k] -= dt
            remaining = plans[peds.crosswalk[k]].walk_remaining(t)
            needed = length / peds.speed[k] + 1.0
            if (
                peds.wait[k] <= 0.0
                and remaining >= needed
                and not _vehicle_on(peds.lines[k], vehicle_xy)
            ):
                peds.walking[k] = True


def _vehicle_on(line: Polyline, vehicle_xy: np.ndarray) -> bool:
    """Any vehicle reference point within 6 m of the crosswalk line."""
    d = np.linalg.norm(line.points[::4, None, :] - vehicle_xy[None], axis=-1)
    return bool((d < 6.0).any())


@dataclass(frozen=True)
class StaticObjects:
    boxes: np.ndarray  # (M, 7) global x, y, z, l, w, h, yaw
    names: tuple[str, ...]

    def plus(self, boxes: np.ndarray, names: list[str]) -> StaticObjects:
        """These objects and more (appended: indices, so track ids, stay stable)."""
        return StaticObjects(
            np.concatenate([self.boxes, np.asarray(boxes).reshape(-1, 7)]), (*self.names, *names)
        )


def place_static_objects(
    network: RoadNetwork, n_parked: int, n_objects: int, rng: np.random.Generator
) -> StaticObjects:
    """Parked cars, cones and barriers along parking strips, 25 m clear of junctions."""
    boxes, names, taken = [], [], []
    kinds = ["vehicle"] * n_parked + [
        str(rng.choice(["traffic_cone", "barrier"])) for _ in range(n_objects)
    ]
    for kind in kinds:
        for _ in range(20):  # a few tries to find a free spot
            k = int(rng.integers(len(network.parking_lines)))
            line = network.parking_lines[k]
            if line.length < 60.0:
                continue
            s = rng.uniform(25.0, line.length - 25.0)
            if any(k == k2 and abs(s - s2) < 7.0 for k2, s2 in taken):
                continue
            x, y, h = line.pose_at(s)
            length, width, height = CAR_SIZE if kind == "vehicle" else STATIC_SIZES[kind]
            boxes.append([x, y, height / 2, length, width, height, h])
            names.append(kind)
            taken.append((k, s))
            break
    x0, y0, x1, _ = network.parking_lot  # a row of cars in the carpark lot
    for x in np.arange(x0 + 3.0, x1 - 2.0, 3.0)[
        rng.random(len(np.arange(x0 + 3.0, x1 - 2.0, 3.0))) < 0.6
    ]:
        boxes.append([x, y0 + 4.0, CAR_SIZE[2] / 2, *CAR_SIZE, np.pi / 2])
        names.append("vehicle")
    return StaticObjects(np.array(boxes, dtype=np.float64).reshape(-1, 7), tuple(names))
