"""PDM-Closed's reference trajectory for the EP normaliser, as navsim v2.2 caches it.

navsim `metric_caching/metric_cache_processor.py` runs `PDMClosedPlanner` once on the current
frame (`pdm_closed_planner.py`, `abstract_pdm_closed_planner.py`):
1. paths: the route centreline and its parallels at -1 m and +1 m (`lateral_offsets`);
2. proposals: on each path, IDM (`idm.py`) for speed-limit fractions 0.2..1.0 of the starting
   lane's limit (15 m/s without one), unrolled by `proposal/pdm_generator.py` against the
   constant-velocity forecast of `pdm_observation.py` (15 proposals, path-major);
3. each proposal's 41 path poses are simulated (LQR + bicycle) and scored on that same forecast,
   without history (HC 1), EP normalised over the 15; the first best internal score wins.

Generator quirks reproduced (navsim_v2_metrics.md §1.3.5):
- the leader is refreshed on even steps only; odd steps copy the previous one, so step 1 copies
  the zero-initialised row: a leader at progress 0 whose gap clamps to the minimum gap;
- the leader is the object in the driving corridor (path ahead over `max target speed x 5 s`,
  buffered by half the ego width, square caps) whose centroid projects ahead of the ego, nearest
  by polygon distance to the ego footprint of the previous step; its progress is the ego's plus
  that distance, its velocity the agent speed projected on the ego heading (0 for statics and
  red lights); without one the leader is the path end with half the ego length as rear length;
- one leader buffer is reused across the proposals of a path within a step, so fields a
  proposal does not set keep the previous proposal's values;
- the proposals start from the ego's projection onto each path (not the ego pose).

`--reference ours` selects `pdm_closed_ours.py` instead (a documented deviation).
"""

from __future__ import annotations

import numpy as np
import shapely

from flowdrive_pipeline.geometry import PACIFICA
from flowdrive_pipeline.metric_cache.cache import MetricCache
from flowdrive_pipeline.metric_cache.idm import IDMParameters, LeadingAgent, idm_step
from flowdrive_pipeline.metric_cache.idm import target_velocities as idm_targets
from flowdrive_pipeline.metric_cache.pdm_observation import ForecastObservation
from flowdrive_pipeline.metric_cache.pdm_path import ParallelPaths, PDMPath
from flowdrive_pipeline.metric_cache.scorer import ScenePrep, score_states
from flowdrive_pipeline.pdm import geometry_ops as G
from flowdrive_pipeline.pdm.simulation import (
    DT,
    NUM_STEPS,
    initial_state_array,
    simulate_lqr_bicycle,
)

REFERENCES = ("navsim", "ours")  # metric-cache PDM-Closed variants (cache --reference)
LATERAL_OFFSETS = (-1.0, 1.0)  # after the centreline itself
TRAJECTORY_POSES = 50  # trajectory_sampling: 4 s + 1 s for TTC (sets the corridor length)
LEADER_UPDATE_RATE = 2  # pdm_generator.py leading_agent_update_rate
PDM_WEIGHTS = (5.0, 5.0, 2.0, 2.0)  # EP, TTC, LK, HC: the internal pdm_score (no EC, /14)
PROGRESS_DISTANCE_THRESHOLD = 5.0


def _driving_corridor(path: PDMPath, start: float, max_target: float) -> shapely.Geometry:
    """pdm_generator.py::_get_driving_corridor."""
    end = start + abs(max_target) * TRAJECTORY_POSES * DT
    ahead = path.substring(start, end)
    return shapely.buffer(ahead, PACIFICA.width / 2, cap_style="square")


class _Obstacles:
    """The forecast's objects and red lights at one step, as the generator queries them
    (built once per refresh step and shared by the three paths). Objects without a forecast
    velocity and red lights are the same at every step: `still` (an earlier step's obstacles)
    lends them their polygons and centroids, so only the moving objects are rebuilt."""

    def __init__(
        self, forecast: ForecastObservation, step: int, still: _Obstacles | None = None
    ) -> None:
        none = np.zeros(len(forecast.red_polygons))
        moving = (forecast.dxy != 0.0).any(1) if len(forecast.boxes) else np.zeros(0, bool)
        self.moving = np.flatnonzero(moving)  # (M,) object rows whose polygon changes
        self.fixed = np.flatnonzero(np.concatenate([~moving, np.ones(len(none), bool)]))
        if still is None:
            self.polygons = np.concatenate([forecast.polygons_at(step), forecast.red_polygons])
            self.centroids = shapely.centroid(self.polygons)
        else:  # corners + t * 0 are the step-0 corners: the same polygons
            self.polygons, self.centroids = still.polygons.copy(), still.centroids.copy()
            if len(self.moving):
                corners = forecast.corners_at(step)[self.moving]  # (M, 4, 2)
                self.polygons[self.moving] = shapely.polygons(corners)
                self.centroids[self.moving] = shapely.centroid(self.polygons[self.moving])
        self.is_red = np.arange(len(self.polygons)) >= len(forecast.boxes)
        self.ignored = np.concatenate([forecast.collided, forecast.red_collided])
        self.is_agent = np.concatenate([forecast.is_agent, none.astype(bool)])
        self.speed = np.concatenate([forecast.speed, none])
        self.heading = np.concatenate([forecast.boxes[:, 2], none])


def refresh_obstacles(forecast: ForecastObservation) -> dict[int, _Obstacles]:
    """The obstacles of every leader refresh step (2, 4, .., 40)."""
    steps = range(LEADER_UPDATE_RATE, NUM_STEPS + 1, LEADER_UPDATE_RATE)
    out: dict[int, _Obstacles] = {}
    for step in steps:
        out[step] = _Obstacles(forecast, step, out.get(LEADER_UPDATE_RATE))
    return out


class _Corridors:
    """The driving corridors of parallel paths and the obstacles in each (pdm_generator.py:
    `_get_intersecting_objects`, and the centroid progress of `_update_leading_agents`).
    Obstacles that never move are queried once, on the first refresh step; the centroids of
    all paths are projected in one exact LineLocator call per step."""

    def __init__(
        self, paths: ParallelPaths, start: np.ndarray, max_target: float, first: _Obstacles
    ) -> None:
        self.paths = paths
        self.corridors = [
            _driving_corridor(p, s, max_target) for p, s in zip(paths.paths, start, strict=True)
        ]
        shapely.prepare(np.asarray(self.corridors, dtype=object))
        self.fixed = self._hits(first, first.fixed)

    def _hits(self, obstacles: _Obstacles, rows: np.ndarray) -> list[tuple[np.ndarray, ...]]:
        """Per path: rows (H,) of `rows` meeting its corridor (not ignored), their centroid
        progress (H,)."""
        hits = [
            rows[shapely.intersects(obstacles.polygons[rows], c) & ~obstacles.ignored[rows]]
            for c in self.corridors
        ]
        counts = [len(h) for h in hits]
        centroids = obstacles.centroids[np.concatenate(hits)]
        xy = np.stack([shapely.get_x(centroids), shapely.get_y(centroids)], -1)  # (sum H, 2)
        line = np.repeat(np.arange(len(hits)), counts)
        progress = self.paths.locator.locate(xy, line)
        return list(zip(hits, np.split(progress, np.cumsum(counts)[:-1]), strict=True))

    def hits(self, obstacles: _Obstacles) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per path: every hit row in index order (navsim's `intersects` order), its progress."""
        out = []
        for (fixed, fixed_progress), (moving, progress) in zip(
            self.fixed, self._hits(obstacles, obstacles.moving), strict=True
        ):
            hits = np.concatenate([fixed, moving])
            order = np.argsort(hits, kind="stable")
            out.append((hits[order], np.concatenate([fixed_progress, progress])[order]))
        return out


def _carried(values: np.ndarray, assigned: np.ndarray) -> np.ndarray:
    """navsim's leader buffer, shared by the proposals of a path: row f holds the value of the
    last row <= f that assigned it ((F,) values, (F,) bool), 0 before any did."""
    last = np.maximum.accumulate(np.where(assigned, np.arange(len(values)), -1))
    return np.where(last >= 0, values[last], 0.0)


def _update_leaders(
    path: PDMPath,
    obstacles: _Obstacles,
    hits: tuple[np.ndarray, np.ndarray],
    progress: np.ndarray,
    poses: np.ndarray,
) -> np.ndarray:
    """pdm_generator.py::_update_leading_agents on a refresh step: the obstacles `hits` in the
    corridor ((H,) rows, (H,) centroid progress), (F,) ego progress and (F, 3) poses of the
    previous step -> (F, 3) leader (progress, velocity, rear length)."""
    hits, centroid_progress = hits
    out = np.zeros((len(progress), 3))
    if not len(hits):  # nothing in the corridor: every proposal drives to the path end
        out[:, 0], out[:, 2] = path.length, PACIFICA.length / 2
        return out
    ahead = centroid_progress[None] > progress[:, None]  # (F, H)
    distances = np.full(ahead.shape, np.inf)
    found = ahead.any(1)  # (F,)
    rows = np.flatnonzero(found)
    if len(rows):
        state = np.zeros((len(rows), 11))
        state[:, :3] = poses[rows]
        footprints = shapely.polygons(G.ego_coords(state)[:, :4])  # (R,)
        distances[rows] = shapely.distance(footprints[:, None], obstacles.polygons[hits][None])
    distances[~ahead] = np.inf
    k = np.argmin(distances, axis=1)  # (F,) first nearest among those ahead
    nearest = hits[k]
    relative = obstacles.heading[nearest] - poses[:, 2]
    relative = np.arctan2(np.sin(relative), np.cos(relative))
    velocity = np.where(
        obstacles.is_agent[nearest], obstacles.speed[nearest] * np.cos(relative), 0.0
    )
    out[:, 0] = np.where(found, progress + distances[np.arange(len(k)), k], path.length)
    out[:, 1] = _carried(velocity, found & ~obstacles.is_red[nearest])
    out[:, 2] = _carried(np.full(len(k), PACIFICA.length / 2), ~found)
    return out


def unroll_proposals(
    path: PDMPath,
    ego_state: np.ndarray,
    targets: np.ndarray,
    forecast: ForecastObservation,
    params: IDMParameters = IDMParameters(),
) -> np.ndarray:
    """One path's IDM proposals: (F,) target speeds -> (F, 41, 3) path poses at 10 Hz
    (pdm_generator.py::generate_proposals for one lateral batch)."""
    return unroll_paths([path], ego_state, targets, refresh_obstacles(forecast), params)


def unroll_paths(
    paths: list[PDMPath],
    ego_state: np.ndarray,
    targets: np.ndarray,
    obstacles_at: dict[int, _Obstacles],
    params: IDMParameters = IDMParameters(),
) -> np.ndarray:
    """The IDM proposals of parallel paths (same vertex count), unrolled together: (F,) target
    speeds -> (Q * F, 41, 3) path-major poses. Each path keeps its own corridor and leaders;
    IDM and interpolation are elementwise, so batching them changes no bit."""
    num_q, num_f = len(paths), len(targets)
    stacked = ParallelPaths(paths)
    start = stacked.locator.locate(np.repeat(ego_state[None, :2], num_q, 0), np.arange(num_q))
    progress = np.repeat(start, num_f)[:, None].repeat(NUM_STEPS + 1, 1)  # (Q*F, 42)
    velocity = np.full((num_q * num_f, NUM_STEPS + 1), float(ego_state[3]))  # rear-axle vx
    poses = np.zeros((num_q * num_f, NUM_STEPS + 1, 3))
    poses[:, 0] = stacked.interpolate(np.repeat(start[:, None], num_f, 1))
    corridors = _Corridors(stacked, start, float(np.max(targets)), obstacles_at[LEADER_UPDATE_RATE])
    leaders = np.zeros((num_q * num_f, 3))  # row 0 of navsim's zero-initialised leader array
    all_targets = np.tile(targets, num_q)
    for step in range(1, NUM_STEPS + 1):
        if step % LEADER_UPDATE_RATE == 0:
            obstacles = obstacles_at[step]
            leaders = np.concatenate([
                _update_leaders(path, obstacles, hits, progress[rows, step - 1],
                                poses[rows, step - 1])
                for path, hits, rows in zip(paths, corridors.hits(obstacles),
                                            _blocks(num_q, num_f), strict=True)
            ])  # fmt: skip
        lead = LeadingAgent(leaders[:, 0], leaders[:, 1], leaders[:, 2])
        progress[:, step], velocity[:, step] = idm_step(
            progress[:, step - 1], velocity[:, step - 1], lead, all_targets, params, DT
        )
        poses[:, step] = stacked.interpolate(progress[:, step].reshape(num_q, num_f))
    return poses


def _blocks(num_q: int, num_f: int) -> list[slice]:
    return [slice(q * num_f, (q + 1) * num_f) for q in range(num_q)]


def internal_scores(
    states: np.ndarray, cache: MetricCache, prep: ScenePrep
) -> tuple[np.ndarray, np.ndarray]:
    """PDMScorer.score_proposals' `pdm_score` (EC masked, /14) of (B, 41, 11) states, and the
    raw progress x multiplier of each."""
    sub = score_states(states, cache, prep, past=None)
    raw = sub.progress * sub.multiplier
    norm = raw.max()
    if norm > PROGRESS_DISTANCE_THRESHOLD:
        ep = np.clip(sub.progress / norm, 0.0, 1.0)
    else:
        ep = np.ones(len(raw))
    w_ep, w_ttc, w_lk, w_hc = PDM_WEIGHTS
    weighted = (w_ep * ep + w_ttc * sub.ttc + w_lk * sub.lk + w_hc * sub.hc) / sum(PDM_WEIGHTS)
    return sub.multiplier * weighted, raw


def navsim_reference(
    cache: MetricCache,
    prep: ScenePrep,
    centerline: PDMPath,
    forecast: ForecastObservation,
    speed_limit: float | None,
) -> tuple[np.ndarray, float]:
    """(41, 3) global rear-axle poses of navsim's chosen PDM-Closed proposal, and its internal
    raw progress x multiplier product."""
    targets = idm_targets(speed_limit)
    paths = [centerline] + [centerline.parallel(offset) for offset in LATERAL_OFFSETS]
    obstacles = refresh_obstacles(forecast)
    poses = unroll_paths(paths, cache.ego_state, targets, obstacles)  # (15, 41, 3)
    states = simulate_lqr_bicycle(poses, initial_state_array(cache.ego_state))
    scores, raw = internal_scores(states, cache, forecast.scene_prep(prep, NUM_STEPS + 1))
    best = int(np.argmax(scores))
    return poses[best], float(raw[best])
