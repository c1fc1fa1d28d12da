"""A stand-in nuPlan for tests: modules named as nuplan-devkit's, with classes that keep its
constructor, attribute and method contract (written from reading nuplan-devkit's
common/actor_state/*, common/maps/maps_datatypes.py, planning/simulation/observation/
observation_type.py), so a plain `pickle.load` of our files can be checked without nuPlan.

    modules = install_fake_nuplan(monkeypatch)   # {module name: module}, in sys.modules
    tracks = pickle.loads(data)["extended_detections_tracks"][0]
"""

from __future__ import annotations

import enum
import math
import sys
import types
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pytest


@dataclass
class TimePoint:
    time_us: int
    __slots__ = "time_us"


@dataclass
class Point2D:
    x: float
    y: float
    __slots__ = "x", "y"


@dataclass
class StateSE2(Point2D):
    heading: float
    __slots__ = "heading"


class StateVector2D:
    __slots__ = "_x", "_y", "_array"

    def __init__(self, x: float, y: float) -> None:
        self._x, self._y = x, y
        self._array = np.array([self.x, self.y], dtype=np.float64)

    @property
    def x(self) -> float:
        return self._x

    @property
    def y(self) -> float:
        return self._y

    @property
    def array(self) -> np.ndarray:
        return self._array


class OrientedBox:
    def __init__(self, center: StateSE2, length: float, width: float, height: float) -> None:
        self._center, self._length, self._width, self._height = center, length, width, height

    @property
    def center(self) -> StateSE2:
        return self._center

    @property
    def length(self) -> float:
        return self._length

    @property
    def width(self) -> float:
        return self._width

    @property
    def height(self) -> float:
        return self._height

    @cached_property
    def geometry(self) -> np.ndarray:
        """(4, 2) corners FL, RL, RR, FR (nuPlan returns a shapely Polygon of these)."""
        c, s = math.cos(self.center.heading), math.sin(self.center.heading)
        out = []
        for lon, lat in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
            dx, dy = lon * self._length / 2, lat * self._width / 2
            out.append((self.center.x + c * dx - s * dy, self.center.y + s * dx + c * dy))
        return np.array(out)


@dataclass(frozen=True)
class SceneObjectMetadata:
    timestamp_us: int
    token: str
    track_id: int | None
    track_token: str | None
    category_name: str | None = None


class TrackedObjectType(enum.Enum):
    VEHICLE = 0, "vehicle"
    PEDESTRIAN = 1, "pedestrian"
    BICYCLE = 2, "bicycle"
    TRAFFIC_CONE = 3, "traffic_cone"
    BARRIER = 4, "barrier"
    CZONE_SIGN = 5, "czone_sign"
    GENERIC_OBJECT = 6, "generic_object"
    EGO = 7, "ego"

    def __new__(cls, value: int, name: str) -> TrackedObjectType:
        member = object.__new__(cls)
        member._value_ = value
        member.fullname = name
        return member


AGENT_TYPES = {TrackedObjectType.VEHICLE, TrackedObjectType.PEDESTRIAN,
               TrackedObjectType.BICYCLE, TrackedObjectType.EGO}  # fmt: skip


class SceneObject:
    def __init__(self, tracked_object_type, oriented_box, metadata) -> None:  # noqa: ANN001
        self._metadata = metadata
        self.instance_token = None
        self._tracked_object_type = tracked_object_type
        self._box = oriented_box

    @property
    def metadata(self) -> SceneObjectMetadata:
        return self._metadata

    @property
    def token(self) -> str:
        return self._metadata.token

    @property
    def track_token(self) -> str | None:
        return self._metadata.track_token

    @property
    def tracked_object_type(self) -> TrackedObjectType:
        return self._tracked_object_type

    @property
    def box(self) -> OrientedBox:
        return self._box

    @property
    def center(self) -> StateSE2:
        return self.box.center


class Agent(SceneObject):
    def __init__(self, tracked_object_type, oriented_box, velocity, metadata) -> None:  # noqa: ANN001
        self._initial_time_stamp = TimePoint(metadata.timestamp_us)
        self._predictions: list = []
        self._past_trajectory = None
        super().__init__(tracked_object_type, oriented_box, metadata)
        self._velocity = velocity
        self._angular_velocity = None

    @property
    def velocity(self) -> StateVector2D:
        return self._velocity

    @property
    def predictions(self) -> list:
        return self._predictions


class StaticObject(SceneObject):
    def __init__(self, tracked_object_type, oriented_box, metadata) -> None:  # noqa: ANN001
        super().__init__(tracked_object_type, oriented_box, metadata)
        self.predictions = None
        self.past_trajectory = None
        self.velocity = StateVector2D(0.0, 0.0)


class TrackedObjects:
    def __init__(self, tracked_objects: list | None = None) -> None:
        self.tracked_objects = sorted(tracked_objects or [],
                                      key=lambda a: a.tracked_object_type.value)  # fmt: skip

    def __len__(self) -> int:
        return len(self.tracked_objects)

    @cached_property
    def _ranges_per_type(self) -> dict:
        """nuPlan's ranges of each type in the sorted list (`is not` compares members)."""
        ranges: dict = {}
        if self.tracked_objects:
            last, start, end = self.tracked_objects[0].tracked_object_type, 0, len(self)
            for idx, agent in enumerate(self.tracked_objects):
                if agent.tracked_object_type is not last:
                    ranges[last] = (start, idx)
                    start, last = idx, agent.tracked_object_type
            ranges[last] = (start, end)
            ranges.update({t: (end, end) for t in TrackedObjectType if t not in ranges})
        return ranges

    def get_tracked_objects_of_type(self, tracked_object_type: TrackedObjectType) -> list:
        if tracked_object_type in self._ranges_per_type:
            start, end = self._ranges_per_type[tracked_object_type]
            return self.tracked_objects[start:end]
        return []

    def get_agents(self) -> list:
        return [o for t in AGENT_TYPES for o in self.get_tracked_objects_of_type(t)]

    def get_static_objects(self) -> list:
        return [o for t in TrackedObjectType if t not in AGENT_TYPES
                for o in self.get_tracked_objects_of_type(t)]  # fmt: skip


@dataclass
class DetectionsTracks:
    tracked_objects: TrackedObjects


class TrafficLightStatusType(enum.IntEnum):
    GREEN = 0
    YELLOW = 1
    RED = 2
    UNKNOWN = 3


@dataclass
class TrafficLightStatusData:
    status: TrafficLightStatusType
    lane_connector_id: int
    timestamp: int


@dataclass
class TrafficLightStatuses:
    traffic_lights: list[TrafficLightStatusData]


_MODULES = {
    "nuplan.common.actor_state.state_representation": (TimePoint, Point2D, StateSE2,
                                                       StateVector2D),
    "nuplan.common.actor_state.oriented_box": (OrientedBox,),
    "nuplan.common.actor_state.scene_object": (SceneObjectMetadata, SceneObject),
    "nuplan.common.actor_state.tracked_objects_types": (TrackedObjectType,),
    "nuplan.common.actor_state.agent": (Agent,),
    "nuplan.common.actor_state.static_object": (StaticObject,),
    "nuplan.common.actor_state.tracked_objects": (TrackedObjects,),
    "nuplan.planning.simulation.observation.observation_type": (DetectionsTracks,),
    "nuplan.common.maps.maps_datatypes": (TrafficLightStatusType, TrafficLightStatusData,
                                          TrafficLightStatuses),
}  # fmt: skip


def install_fake_nuplan(monkeypatch: pytest.MonkeyPatch) -> dict[str, types.ModuleType]:
    """Put the fake modules (and their parent packages) into sys.modules for one test."""
    modules: dict[str, types.ModuleType] = {}
    for name, classes in _MODULES.items():
        parts = name.split(".")
        for depth in range(1, len(parts)):
            parent = ".".join(parts[:depth])
            if parent not in modules:
                package = types.ModuleType(parent)
                package.__path__ = []
                modules[parent] = package
        module = types.ModuleType(name)
        for cls in classes:
            setattr(module, cls.__name__, cls)
        modules[name] = module
    for name, module in modules.items():
        monkeypatch.setitem(sys.modules, name, module)
    return modules
