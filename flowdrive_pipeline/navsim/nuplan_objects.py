"""Stand-ins for the nuPlan objects navsim keeps in a synthetic scene's `extended_*` lists.

    tracks = detections_tracks(boxes, names, velocities, instance_tokens, track_tokens, t_us)
    lights = traffic_light_statuses([(lane_connector_id, is_red), ...], t_us)
    data = foreign_dumps(obj, NUPLAN_NAMES)   # navsim/foreign_pickle.py

Each class holds exactly the attributes (or `__slots__`) that nuPlan's own `__init__` leaves
on its object, in the same order, so the pickle (NEWOBJ + BUILD of that state, foreign_pickle)
unpickles into nuPlan's real class with nuPlan installed. Read from nuplan-devkit:
- `common/actor_state/state_representation.py`: `TimePoint` (dataclass, slot `time_us`),
  `Point2D` (slots x, y), `StateSE2(Point2D)` (slot heading), `StateVector2D` (slots
  `_x, _y, _array`, the array float64 [x, y]);
- `oriented_box.py`: `OrientedBox` (`_center, _length, _width, _height`; its `geometry`
  cached_property fills `__dict__` lazily, so it is left out and computed after loading);
- `scene_object.py`: `SceneObjectMetadata` (frozen dataclass: timestamp_us, token, track_id,
  track_token, category_name) and `SceneObject.__init__` (`_metadata, instance_token = None,
  _tracked_object_type, _box`);
- `agent.py` / `agent_temporal_state.py` / `agent_state.py`: `Agent` =
  `_initial_time_stamp = TimePoint(metadata.timestamp_us)`, `_predictions = []`,
  `_past_trajectory = None`, the SceneObject fields, `_velocity`, `_angular_velocity = None`;
- `static_object.py`: `StaticObject` = the SceneObject fields, `predictions = None`,
  `past_trajectory = None`, `velocity = StateVector2D(0, 0)`;
- `tracked_objects.py`: `TrackedObjects.__init__` sorts the list by `tracked_object_type.value`
  (stable); `get_tracked_objects_of_type` relies on that order through the cached
  `_ranges_per_type`, which is left out (computed on first use). Pickled by `__dict__` as
  nuPlan's own objects are, so the stand-in sorts;
- `tracked_objects_types.py`: `TrackedObjectType` (Enum, values 0-7; pickled `cls(value)`);
- `maps/maps_datatypes.py`: `TrafficLightStatusType` (IntEnum GREEN 0, YELLOW 1, RED 2,
  UNKNOWN 3), `TrafficLightStatusData(status, lane_connector_id: int, timestamp: int)`,
  `TrafficLightStatuses(traffic_lights)`;
- `planning/simulation/observation/observation_type.py`: `DetectionsTracks(tracked_objects)`.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from flowdrive_pipeline.navsim.foreign_pickle import ByValue

_STATE = "nuplan.common.actor_state.state_representation"
_MAPS = "nuplan.common.maps.maps_datatypes"


class TimePoint:
    __slots__ = ("time_us",)

    def __init__(self, time_us: int) -> None:
        self.time_us = int(time_us)


class Point2D:
    __slots__ = ("x", "y")

    def __init__(self, x: float, y: float) -> None:
        self.x, self.y = float(x), float(y)


class StateSE2(Point2D):
    __slots__ = ("heading",)

    def __init__(self, x: float, y: float, heading: float) -> None:
        super().__init__(x, y)
        self.heading = float(heading)


class StateVector2D:
    __slots__ = ("_x", "_y", "_array")

    def __init__(self, x: float, y: float) -> None:
        self._x, self._y = float(x), float(y)
        self._array = np.array([self._x, self._y], dtype=np.float64)

    @property
    def x(self) -> float:
        return self._x

    @property
    def y(self) -> float:
        return self._y


class OrientedBox:
    def __init__(self, center: StateSE2, length: float, width: float, height: float) -> None:
        self._center = center
        self._length, self._width, self._height = float(length), float(width), float(height)

    @property
    def center(self) -> StateSE2:
        return self._center


@dataclass(frozen=True)
class SceneObjectMetadata:
    timestamp_us: int
    token: str
    track_id: int | None
    track_token: str | None
    category_name: str | None = None


class TrackedObjectType(ByValue, enum.Enum):
    VEHICLE = 0
    PEDESTRIAN = 1
    BICYCLE = 2
    TRAFFIC_CONE = 3
    BARRIER = 4
    CZONE_SIGN = 5
    GENERIC_OBJECT = 6
    EGO = 7


# nuplan tracked_objects_types.py AGENT_TYPES: the types built as Agent (with a velocity)
AGENT_TYPES = frozenset({TrackedObjectType.VEHICLE, TrackedObjectType.PEDESTRIAN,
                         TrackedObjectType.BICYCLE, TrackedObjectType.EGO})  # fmt: skip
# navsim navsim_scenario_utils.py `tracked_object_types`: OpenScene gt_names -> nuPlan type
TYPE_OF_NAME = {t.name.lower(): t for t in TrackedObjectType}


class _SceneObject:
    def __init__(
        self,
        tracked_object_type: TrackedObjectType,
        box: OrientedBox,
        metadata: SceneObjectMetadata,
    ) -> None:
        self._metadata = metadata
        self.instance_token = None
        self._tracked_object_type = tracked_object_type
        self._box = box

    @property
    def tracked_object_type(self) -> TrackedObjectType:
        return self._tracked_object_type

    @property
    def box(self) -> OrientedBox:
        return self._box

    @property
    def metadata(self) -> SceneObjectMetadata:
        return self._metadata


class Agent(_SceneObject):
    def __init__(
        self,
        tracked_object_type: TrackedObjectType,
        box: OrientedBox,
        velocity: StateVector2D,
        metadata: SceneObjectMetadata,
    ) -> None:
        self._initial_time_stamp = TimePoint(metadata.timestamp_us)
        self._predictions: list = []
        self._past_trajectory = None
        super().__init__(tracked_object_type, box, metadata)
        self._velocity = velocity
        self._angular_velocity = None

    @property
    def velocity(self) -> StateVector2D:
        return self._velocity


class StaticObject(_SceneObject):
    def __init__(
        self,
        tracked_object_type: TrackedObjectType,
        box: OrientedBox,
        metadata: SceneObjectMetadata,
    ) -> None:
        super().__init__(tracked_object_type, box, metadata)
        self.predictions = None
        self.past_trajectory = None
        self.velocity = StateVector2D(0.0, 0.0)


class TrackedObjects:
    def __init__(self, tracked_objects: list[Agent | StaticObject]) -> None:
        # nuPlan's __init__ sorts (stable) by type; pickling by __dict__ skips it, so do it here
        self.tracked_objects = sorted(tracked_objects, key=lambda o: o.tracked_object_type.value)


@dataclass
class DetectionsTracks:
    tracked_objects: TrackedObjects


class TrafficLightStatusType(ByValue, enum.IntEnum):
    GREEN = 0
    YELLOW = 1
    RED = 2
    UNKNOWN = 3


@dataclass
class TrafficLightStatusData:
    status: TrafficLightStatusType
    lane_connector_id: int
    timestamp: int  # µs, as nuPlan declares it


@dataclass
class TrafficLightStatuses:
    traffic_lights: list[TrafficLightStatusData] = field(default_factory=list)


NUPLAN_NAMES = {
    TimePoint: (_STATE, "TimePoint"),
    Point2D: (_STATE, "Point2D"),
    StateSE2: (_STATE, "StateSE2"),
    StateVector2D: (_STATE, "StateVector2D"),
    OrientedBox: ("nuplan.common.actor_state.oriented_box", "OrientedBox"),
    SceneObjectMetadata: ("nuplan.common.actor_state.scene_object", "SceneObjectMetadata"),
    TrackedObjectType: ("nuplan.common.actor_state.tracked_objects_types", "TrackedObjectType"),
    Agent: ("nuplan.common.actor_state.agent", "Agent"),
    StaticObject: ("nuplan.common.actor_state.static_object", "StaticObject"),
    TrackedObjects: ("nuplan.common.actor_state.tracked_objects", "TrackedObjects"),
    DetectionsTracks: ("nuplan.planning.simulation.observation.observation_type",
                       "DetectionsTracks"),  # fmt: skip
    TrafficLightStatusType: (_MAPS, "TrafficLightStatusType"),
    TrafficLightStatusData: (_MAPS, "TrafficLightStatusData"),
    TrafficLightStatuses: (_MAPS, "TrafficLightStatuses"),
}


def _wrap(angle: float) -> float:
    """navsim pdm_geometry_utils.normalize_angle: arctan2(sin, cos), in (-pi, pi]."""
    return float(np.arctan2(np.sin(angle), np.cos(angle)))


def detections_tracks(
    boxes: np.ndarray,
    names: list[str],
    velocities: np.ndarray,
    instance_tokens: list[str],
    track_tokens: list[str],
    timestamp_us: int,
) -> DetectionsTracks:
    """(N, 7) global boxes (x, y, z, l, w, h, heading), (N, 2) global velocities -> one
    frame's DetectionsTracks, built as navsim's `annotations_to_detection_tracks` builds it
    (navsim_scenario_utils.py): metadata token = instance token, track_id None, OrientedBox
    from (x, y, heading) and (l, w, h), Agent for AGENT_TYPES else StaticObject."""
    objects: list[Agent | StaticObject] = []
    for k, name in enumerate(names):
        kind = TYPE_OF_NAME.get(name)
        if kind is None:
            raise ValueError(f"annotation name {name!r} has no nuPlan TrackedObjectType")
        x, y, _, length, width, height, heading = (float(v) for v in boxes[k])
        box = OrientedBox(StateSE2(x, y, _wrap(heading)), length, width, height)
        meta = SceneObjectMetadata(int(timestamp_us), str(instance_tokens[k]), None,
                                   str(track_tokens[k]))  # fmt: skip
        if kind in AGENT_TYPES:
            objects.append(Agent(kind, box, StateVector2D(*velocities[k][:2]), meta))
        else:
            objects.append(StaticObject(kind, box, meta))
    return DetectionsTracks(TrackedObjects(objects))


def traffic_light_statuses(
    lights: list[tuple[int, bool]], timestamp_us: int
) -> TrafficLightStatuses:
    """One frame's (lane connector id, is red) pairs as navsim's scenario reads in-log lights:
    RED if red else GREEN (navsim_scenario.py get_traffic_light_status_at_iteration)."""
    red, green = TrafficLightStatusType.RED, TrafficLightStatusType.GREEN
    return TrafficLightStatuses(
        [TrafficLightStatusData(red if is_red else green, int(c), int(timestamp_us))
         for c, is_red in lights]  # fmt: skip
    )
