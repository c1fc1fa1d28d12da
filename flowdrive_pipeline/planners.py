"""Every planner behind one protocol and one name -> factory registry.

    planner = build_planner("constant-velocity")            # rule-based, reads the metric cache
    out = planner.predict(caches)                           # {"poses": (B, 1, 8, 3), "scores"}
    model = build_planner("flowdrive", cfg, anchors)        # learned (torch), reads the features

`evaluate --agent NAME` builds the planners that read the metric cache; experiment presets name
a learned planner in `model.kind` (validated against `LEARNED`). Factories are "module:attribute"
strings resolved on first use, so this module imports nothing heavy (no torch for `evaluate`) and
the model package can validate names against it without an import cycle.

A new baseline agent: one `PlannerEntry` here plus its class (rule-based ones beside the others
in metrics/agents.py, learned ones in model/).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any, Literal, Protocol

from flowdrive_pipeline.errors import ConfigError


class Planner(Protocol):
    """K scored ego-frame trajectories per scene: 8 (x, y, heading) poses at 0.5 s steps.

    `batch` is what the planner reads (`PlannerEntry.reads`): a list of `MetricCache` for the
    rule-based agents, a collated cache batch for the learned models. Learned models are also
    `nn.Module`s with `forward(batch)` and `compute_loss(outputs, batch)` (model/flowdrive.py).
    """

    def predict(self, batch: Any, generator: Any = None) -> dict[str, Any]:
        """{"poses": (B, K, 8, 3), "scores": (B, K) in [0, 1], ...}"""
        ...


@dataclass(frozen=True)
class PlannerEntry:
    name: str
    factory: str  # "module:attribute" of the planner's class
    reads: Literal["metric_cache", "features"]  # privileged scene state, or the cached sensors
    description: str
    needs_anchors: bool = False  # built with the K-Means anchors (K, 8, 2)
    uses_fields: bool = False  # trained on the fields targets (when its flow head is on)

    @property
    def learned(self) -> bool:
        return self.reads == "features"


PLANNERS: dict[str, PlannerEntry] = {
    entry.name: entry
    for entry in (
        PlannerEntry("human", "flowdrive_pipeline.metrics.agents:HumanAgent", "metric_cache",
                     "the logged human future (navsim agents/human_agent.py)"),
        PlannerEntry("constant-velocity",
                     "flowdrive_pipeline.metrics.agents:ConstantVelocityAgent", "metric_cache",
                     "the current velocity held for 4 s (navsim constant_velocity_agent.py)"),
        PlannerEntry("pdm-closed", "flowdrive_pipeline.metrics.agents:PDMClosedAgent",
                     "metric_cache", "the metric cache's privileged PDM-Closed reference"),
        PlannerEntry("flowdrive", "flowdrive_pipeline.model.flowdrive:FlowDriveModel",
                     "features", "FlowDrive (paper Fig. 3)", needs_anchors=True,
                     uses_fields=True),
        PlannerEntry("transfuser", "flowdrive_pipeline.model.baselines:TransFuserPlanner",
                     "features", "TransFuser perception + an MLP trajectory head"),
        PlannerEntry("ego-mlp", "flowdrive_pipeline.model.baselines:EgoStatusMLP", "features",
                     "an MLP on the ego status only (navsim ego_status_mlp_agent.py)"),
    )
}  # fmt: skip
RULE_BASED: tuple[str, ...] = tuple(n for n, e in PLANNERS.items() if not e.learned)
LEARNED: tuple[str, ...] = tuple(n for n, e in PLANNERS.items() if e.learned)


def planner_entry(name: str) -> PlannerEntry:
    if name not in PLANNERS:
        raise ConfigError(f"unknown planner {name!r}; choose one of {', '.join(PLANNERS)}")
    return PLANNERS[name]


def build_planner(name: str, *args: Any) -> Planner:
    """The planner `name`, its class called with `args` (a learned model: its `ModelConfig`,
    and the anchors when `needs_anchors`)."""
    module, attribute = planner_entry(name).factory.split(":")
    return getattr(importlib.import_module(module), attribute)(*args)
