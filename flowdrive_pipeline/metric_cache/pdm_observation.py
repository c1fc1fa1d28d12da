"""What navsim's PDM-Closed sees while the metric cache is built: a constant-velocity forecast.

navsim `pdm_planner/observation/pdm_observation.py::PDMObservation.update` and
`pdm_object_manager.py::PDMObjectManager`, as `metric_cache_processor.py` calls them (planner
input = the current frame only):
- objects: the current frame's detections, EGO dropped, none farther than 100 m from the ego
  centre; the nearest 50 static objects, 50 vehicles, 25 pedestrians, 10 bicycles, in that
  order (static, then vehicles, pedestrians, bicycles; each by distance to the ego centre);
- agents move at constant velocity along their box heading (flipped when the velocity points
  backwards), statics stay; forecasts are refreshed every 2 steps (`observation_sample_res=2`:
  step t sees the forecast at 2 * (t // 2) * 0.1 s);
- red lights: the on-route lane connectors red in the *first* frame, for the whole horizon;
- objects overlapping the ego footprint at t = 0 are ignored (`collided_track_ids`; a red light
  only when the ego lies within it).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import shapely

from flowdrive_pipeline.geometry import PACIFICA
from flowdrive_pipeline.metric_cache.scene_prep import STOPPED_TRACK_SPEED, ScenePrep
from flowdrive_pipeline.pdm import geometry_ops as G

MAP_RADIUS = 100.0
MAX_STATIC_OBJECTS = 50
MAX_DYNAMIC_OBJECTS = (("vehicle", 50), ("pedestrian", 25), ("bicycle", 10))
SAMPLE_RESOLUTION = 2  # observation_sample_res
SAMPLE_INTERVAL = 0.1  # s
AGENT_NAMES = ("vehicle", "pedestrian", "bicycle", "ego")  # nuplan AGENT_TYPES


def _normalize(angle: np.ndarray) -> np.ndarray:
    return np.arctan2(np.sin(angle), np.cos(angle))  # pdm_geometry_utils.normalize_angle


@dataclass
class Detections:
    """The current frame's objects in the global frame (navsim_scenario_utils conversion)."""

    boxes: np.ndarray  # (N, 5) centre x, y, heading, length, width
    velocity: np.ndarray  # (N, 2) global, zero for static objects
    names: np.ndarray  # (N,) gt_names


def ego_footprint(pose: np.ndarray) -> shapely.Polygon:
    """nuplan CarFootprint.build_from_rear_axle(pose).geometry for the Pacifica."""
    state = np.zeros(11)
    state[:3] = pose
    return shapely.Polygon(G.ego_coords(state)[:4])


def _ordered_objects(det: Detections, ego_center: np.ndarray) -> np.ndarray:
    """Indices in PDMObjectManager.get_nearest_objects order, capped per type."""
    near = np.hypot(*(det.boxes[:, :2] - ego_center).T) <= MAP_RADIUS
    dist = np.sqrt(((det.boxes[:, :2] - ego_center) ** 2.0).sum(axis=-1))
    groups = [(np.flatnonzero(near & ~np.isin(det.names, AGENT_NAMES)), MAX_STATIC_OBJECTS)]
    groups += [(np.flatnonzero(near & (det.names == n)), cap) for n, cap in MAX_DYNAMIC_OBJECTS]
    order = [idx[np.argsort(dist[idx])][:cap] for idx, cap in groups]
    return np.concatenate(order).astype(np.int64)


@dataclass
class ForecastObservation:
    """Objects (static first) and first-frame red lights, with PDM-Closed's forecast."""

    boxes: np.ndarray  # (N, 5) at t = 0
    dxy: np.ndarray  # (N, 2) forecast velocity [m/s]
    speed: np.ndarray  # (N,) |velocity| (nuplan StateVector2D.magnitude)
    is_agent: np.ndarray  # (N,) bool: an nuplan Agent (velocity known), else StaticObject
    collided: np.ndarray  # (N,) bool: overlaps the ego at t = 0 -> ignored
    red_polygons: np.ndarray  # (L,) on-route connectors red in the first frame
    red_collided: np.ndarray  # (L,) bool: the ego lies within it at t = 0 -> ignored

    @classmethod
    def from_detections(
        cls, det: Detections, ego_pose: np.ndarray, red_polygons: np.ndarray
    ) -> ForecastObservation:
        center = ego_pose[:2] + PACIFICA.rear_axle_to_center * np.array(
            [np.cos(ego_pose[2]), np.sin(ego_pose[2])]
        )
        keep = _ordered_objects(det, center)
        boxes, velocity = det.boxes[keep], det.velocity[keep]
        is_agent = np.isin(det.names[keep], AGENT_NAMES)
        speed = np.hypot(velocity[:, 0], velocity[:, 1])
        forward = np.abs(_normalize(boxes[:, 2] - np.arctan2(velocity[:, 1], velocity[:, 0])))
        heading = np.where(forward < np.pi / 2, boxes[:, 2], _normalize(boxes[:, 2] + np.pi))
        dxy = np.stack([np.cos(heading) * speed, np.sin(heading) * speed], -1)
        dxy[~is_agent] = 0.0
        ego = ego_footprint(ego_pose)
        reds = np.asarray(red_polygons, dtype=object).reshape(-1)
        polygons = shapely.polygons(G.agent_corners(boxes)) if len(boxes) else np.zeros(0, object)
        return cls(
            boxes=boxes,
            dxy=dxy,
            speed=np.where(is_agent, speed, 0.0),
            is_agent=is_agent,
            collided=shapely.intersects(polygons, ego).astype(bool),
            red_polygons=reds,
            red_collided=(shapely.intersects(reds, ego) & shapely.within(ego, reds)).astype(bool),
        )

    @staticmethod
    def forecast_time(step: int) -> float:
        """Seconds of the forecast that step `step` (10 Hz) sees: `float(sample) * 0.1` with
        sample = the step rounded down to the sample resolution."""
        return float((step // SAMPLE_RESOLUTION) * SAMPLE_RESOLUTION) * SAMPLE_INTERVAL

    def corners_at(self, step: int) -> np.ndarray:
        """(N, 4, 2) object corners at `step`: coords + delta_t * dxy (pdm_observation.py)."""
        return G.agent_corners(self.boxes) + self.forecast_time(step) * self.dxy[:, None]

    def polygons_at(self, step: int) -> np.ndarray:
        """(N,) object polygons at `step` (the occupancy map without the red lights)."""
        if not len(self.boxes):
            return np.zeros(0, object)
        return shapely.polygons(self.corners_at(step))

    def scene_prep(self, base: ScenePrep, num_steps: int) -> ScenePrep:
        """The scorer's arrays for PDM-Closed's internal scoring: `base`'s map, this forecast's
        objects (collided ones removed) and the first-frame red lights at every step."""
        corners = np.stack([self.corners_at(t) for t in range(num_steps)])  # (T, N, 4, 2)
        centers = corners.mean(axis=2) if len(self.boxes) else np.zeros((num_steps, 0, 2))
        present = np.broadcast_to(~self.collided, (num_steps, len(self.boxes))).copy()
        sizes = self.boxes[:, 3:5]
        G.prepare_all(self.red_polygons)
        return replace(
            base,
            corners=corners,
            centers=centers,
            present=present,
            radius=G.bounding_radius(sizes[:, 0], sizes[:, 1]),
            inner_radius=sizes.min(axis=1) / 2.0 if len(sizes) else np.zeros(0),
            is_agent=self.is_agent,
            stopped=~self.is_agent | (self.speed <= STOPPED_TRACK_SPEED),
            red_polygons=[(p, np.ones(num_steps, bool)) for p in self.red_polygons],
        )
