"""The expert ego: route choice at junctions, lane changes, comfortable speed control.

The ego is vehicle 0 of the fleet with its reference point at the rear axle (NAVSIM's ego
frame). It picks a connector on entering each lane (straight twice as likely as a turn); a turn
from the wrong lane, or an occasional whim, asks for a lane change to the neighbouring lane,
done only with safe gaps over `lane_change_length` m as a quintic lateral profile. Acceleration
is the IDM response to vehicles, pedestrians and stop lines, then jerk-limited so the logged
motion stays well inside NAVSIM's comfort bounds (navsim_v2_metrics.md §1.3.8).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flowdrive_pipeline.geometry import PACIFICA
from flowdrive_pipeline.synth.roads import LANE_WIDTH, RoadNetwork
from flowdrive_pipeline.synth.traffic import LOOKAHEAD, DriverParams, Fleet

EGO_DRIVER = DriverParams(
    a_max=1.2,
    b_comf=2.0,
    b_max=3.5,
    headway=1.5,
    min_gap=2.5,
    a_lat=2.0,
    b_preview=0.8,
    clear_margin=0.5,
)
JERK_UP = 1.5  # m/s^3 (HC bound: |lon jerk| < 4.13)
JERK_DOWN = 3.0
EGO_FRONT = PACIFICA.front_length  # rear axle -> front bumper
EGO_REAR = PACIFICA.rear_length


@dataclass
class Expert:
    rng: np.random.Generator
    lc_offset: float = 0.0  # lateral offset at the lane change start (m, left positive)
    lc_travel: float = 0.0  # distance driven since then
    lc_length: float = 1.0
    lc_old_lane: int = -1
    target_connector: int = -1  # the connector the ego wants to take next
    lane_change_to: int = -1  # lane the ego should change to, -1 none
    a_prev: float = 0.0
    lane_changes: int = 0
    seen_lane: int = -1

    @property
    def changing(self) -> bool:
        return self.lc_offset != 0.0

    def lateral(self) -> tuple[float, float]:
        """(lateral offset m, d offset / d station) of the ongoing lane change."""
        if not self.changing:
            return 0.0, 0.0
        tau = min(self.lc_travel / self.lc_length, 1.0)
        q = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
        dq = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / self.lc_length
        return self.lc_offset * (1.0 - q), -self.lc_offset * dq


def choose_connector(
    network: RoadNetwork, lane_fid: int, rng: np.random.Generator
) -> tuple[int, int]:
    """(connector, lane it starts from) among all connectors of the lane's roadblock."""
    lane = network.segments[lane_fid]
    lanes = network.roadblock_lanes[lane.group]
    options = [(c, fid) for fid in lanes for c in network.segments[fid].successors]
    weights = np.array([2.0 if network.segments[c].turn == "straight" else 1.0 for c, _ in options])
    # prefer staying in lane: straight connectors from the current lane count double again
    weights *= np.array([1.5 if fid == lane_fid else 1.0 for _, fid in options])
    k = int(rng.choice(len(options), p=weights / weights.sum()))
    return options[k]


def plan_from(network: RoadNetwork, first_connector: int, rng: np.random.Generator) -> list[int]:
    """A plan: the connector, its exit lane, then random connectors/lanes to LOOKAHEAD m."""
    plan = [first_connector, network.segments[first_connector].successors[0]]
    ahead = sum(network.segments[f].line.length for f in plan)
    while ahead < LOOKAHEAD:
        options = network.segments[plan[-1]].successors
        plan.append(options[int(rng.integers(len(options)))])
        ahead += network.segments[plan[-1]].line.length
    return plan


def on_new_lane(expert: Expert, fleet: Fleet, network: RoadNetwork) -> None:
    """Pick the next connector when the ego enters a lane; ask for a lane change if needed."""
    lane_fid = int(fleet.seg[0])
    if network.segments[lane_fid].is_connector or lane_fid == expert.seen_lane:
        return
    expert.seen_lane = lane_fid
    connector, source = choose_connector(network, lane_fid, expert.rng)
    expert.target_connector = connector
    if source == lane_fid:
        fleet.plan[0] = plan_from(network, connector, expert.rng)
        expert.lane_change_to = -1
    else:
        own = network.segments[lane_fid].successors
        fleet.plan[0] = plan_from(network, own[int(expert.rng.integers(len(own)))], expert.rng)
        expert.lane_change_to = source


def _lane_change_safe(fleet: Fleet, network: RoadNetwork, target: int, s_target: float) -> bool:
    v = float(fleet.v[0])
    for j in range(1, len(fleet)):
        on_target = int(fleet.seg[j]) == target
        into_target = target in network.segments[int(fleet.seg[j])].successors
        if not (on_target or into_target):
            continue
        sj = (
            fleet.s[j]
            if on_target
            else fleet.s[j] - network.segments[int(fleet.seg[j])].line.length
        )
        ahead = sj - fleet.rear[j] - (s_target + EGO_FRONT)
        behind = (s_target - EGO_REAR) - (sj + fleet.front[j])
        if sj >= s_target and ahead < max(8.0, 1.0 * v + 3.0):
            return False
        if sj < s_target and behind < max(
            10.0, 1.5 * fleet.v[j] + 3.0 + 2.0 * max(fleet.v[j] - v, 0.0)
        ):
            return False
    return True


def try_lane_change(expert: Expert, fleet: Fleet, network: RoadNetwork) -> None:
    """Start the requested lane change when gaps allow; give up close to the junction."""
    if expert.lane_change_to < 0 or expert.changing:
        return
    lane = network.segments[int(fleet.seg[0])]
    v = float(fleet.v[0])
    length = max(30.0, 3.5 * v)
    room = lane.stop_s - fleet.s[0] - EGO_FRONT
    if room < length + 5.0 or v < 3.0:
        if room < length + 5.0:
            expert.lane_change_to = -1  # too late: keep the connector of the current lane
        return
    target = network.segments[expert.lane_change_to]
    s_target = float(fleet.s[0]) * target.line.length / lane.line.length
    if not _lane_change_safe(fleet, network, target.fid, s_target):
        return
    expert.lc_offset = LANE_WIDTH if target.fid == lane.right else -LANE_WIDTH
    expert.lc_travel, expert.lc_length, expert.lc_old_lane = 0.0, length, lane.fid
    fleet.seg[0], fleet.s[0] = target.fid, s_target
    fleet.plan[0] = plan_from(network, expert.target_connector, expert.rng)
    expert.seen_lane = target.fid
    expert.lane_change_to = -1
    expert.lane_changes += 1


def update_lane_change(expert: Expert, distance: float) -> None:
    if expert.changing:
        expert.lc_travel += distance
        if expert.lc_travel >= expert.lc_length:
            expert.lc_offset, expert.lc_old_lane = 0.0, -1


def smooth_acceleration(expert: Expert, a_wanted: float, dt: float) -> float:
    """Jerk-limited, clamped acceleration command."""
    a = float(np.clip(a_wanted, expert.a_prev - JERK_DOWN * dt, expert.a_prev + JERK_UP * dt))
    a = float(np.clip(a, -EGO_DRIVER.b_max, EGO_DRIVER.a_max))
    expert.a_prev = a
    return a
