"""Typed model configuration: perception, flow field, planner, loss weights.

Everything here is plain (ints, floats, bools, strings, tuples) so a checkpoint can store the
resolved config as a dict and be read back with `torch.load(weights_only=True)`.
Presets live in `manifests/experiments/*.toml` (tables `[model]`, `[perception]`, `[flow]`,
`[planner]`, `[loss]`, `[train]`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, get_type_hints

from flowdrive_pipeline.config import check_field_types, check_numbers
from flowdrive_pipeline.errors import ConfigError
from flowdrive_pipeline.planners import LEARNED

POSITIVES = ("prediction", "kmeans", "refined")
SELECTIONS = ("argmax", "blend")  # planner.selection (predict/selection.py)
PERCEPTION_SOURCES = ("sensors", "ground_truth")
NUM_POSES = 8  # 4 s at 0.5 s (NAVSIM trajectory sampling)
STATUS_DIM = 8  # driving command 4 + velocity 2 + acceleration 2 (navsim TransFuser status)


@dataclass
class PerceptionConfig:
    """TransFuser-style perception (navsim transfuser_config.py, scaled by the preset)."""

    camera_hw: tuple[int, int] = (64, 256)  # camera resized to this inside the model (H, W)
    lidar_hw: tuple[int, int] = (64, 64)  # LiDAR BEV average-pooled to this inside the model
    backbone: str = "resnet"  # "resnet" (written here) or "timm:<name>" (optional extra)
    widths: tuple[int, ...] = (16, 32, 64, 128)  # channels of the 4 ResNet stages (R34: 64..512)
    image_depths: tuple[int, ...] = (1, 1, 1, 1)  # BasicBlocks per stage (R34: 3, 4, 6, 3)
    lidar_depths: tuple[int, ...] = (1, 1, 1, 1)
    gpt_layers: int = 1  # GPT blocks per fusion stage (TransFuser: 2)
    gpt_heads: int = 4
    image_anchor_hw: tuple[int, int] = (2, 8)  # image tokens per fusion stage (TransFuser 8x32)
    lidar_anchor_hw: tuple[int, int] = (4, 4)  # LiDAR tokens per fusion stage (TransFuser 8x8)
    d_model: int = 64  # query / token width (TransFuser: 256)
    num_heads: int = 4
    ffn_dim: int = 128
    decoder_layers: int = 1  # ego + agent query decoder (TransFuser: 3)
    bev_channels: int = 32  # FPN BEV map width (TransFuser: 64)
    num_agents: int = 30  # detection queries (navsim num_bounding_boxes)
    num_bev_classes: int = 7
    dropout: float = 0.0
    # what the planner head is fed: "sensors" (camera + LiDAR through TransFuser) or
    # "ground_truth" (the cached BEV semantics, red lights, agent boxes and velocities: the
    # ground-truth-perception bound; reads no sensor tensor)
    source: str = "sensors"
    # earlier LiDAR sweeps stacked onto the current one as input channels (0-3; navsim scenes
    # carry 3 before the current frame); TransFuser reads the current sweep only (0)
    lidar_history: int = 0
    # the agent head also regresses each vehicle's velocity (vx, vy; L1 with the box), which
    # one frame cannot show; TransFuser's agent head has none (False)
    agent_velocity: bool = False
    # pedestrian detection queries (their own head and Hungarian loss on the cached 16 nearest
    # pedestrians); navsim's TransFuser detects vehicles only (0)
    num_pedestrians: int = 0


@dataclass
class FlowConfig:
    """Flow Field Learning (FlowDrive Sec. 3.2, eq. 4)."""

    enabled: bool = True  # ablation switch `flow`
    query_hw: tuple[int, int] = (8, 8)  # learnable queries = cells of this grid, then upsampled
    # F_flow conditions the planner (Sec. 3: "the learned flow features ... condition the
    # planner", Fig. 3): the flow tokens join the context of the planner's second
    # cross-attention. False: F_flow reaches the planner only through the refined anchors.
    condition_planner: bool = True
    field_hw: tuple[int, int] = (0, 0)  # target grid (Hf, Wf); filled from the data at train time
    # per-field standardisation of the targets (U - mean) / std; filled from training data
    risk_mean: float = 0.0
    risk_std: float = 1.0
    lane_mean: float = 0.0
    lane_std: float = 1.0


@dataclass
class PlannerConfig:
    """Flow-aware anchor refinement (Sec. 3.3) and motion-decoupled diffusion planner (Sec. 3.4)."""

    num_anchors: int = 20  # K-Means anchors (FlowDrive Sec. 4.2: 20)
    adaptive_anchors: bool = True  # ablation switch: off = fixed K-Means anchors
    motion_decoupling: bool = True  # ablation switch: off = shared head feature (DiffusionDrive)
    decoder_layers: int = 2  # cascaded decoder layers (DiffusionDrive / FlowDrive: 2)
    refine_layers: int = 1  # E_ego transformer encoder layers (FlowDrive Sec. 4.2: 1)
    num_train_timesteps: int = 1000  # DDPM schedule length (DiffusionDrive)
    train_t_max: int = 50  # truncated diffusion: t ~ U[0, 50) during training
    infer_t_start: int = 20  # inference: noise the anchors to t=20, then DDIM 20 -> 10 -> 0
    infer_steps: int = 2
    residual_base: str = "anchor"  # first layer x0 = anchor + offset ("noisy": DiffusionDrive)
    # y_k of eq. 10 and eq. 11, one positive for both, always from detached tensors: "kmeans",
    # the mode whose fixed K-Means anchor is nearest the GT (DiffusionDrive's label); "prediction",
    # the mode whose last-layer predicted trajectory is nearest (eq. 10 as printed); "refined",
    # the mode whose refined anchor is. Default "kmeans", a deviation from eq. 10's wording: it
    # is the only label not defined by what is being learned, so the mode
    # classifier has a target the scene alone determines and a mode keeps its identity from
    # frame to frame. On held-out navtrain of an 8-log world the two did not differ beyond noise
    # (validation mode CE of both rose with training: the classifier memorises that world).
    positive: str = "kmeans"
    # eq. 5 offsets bounded: A~0 = A + radius_h * tanh(.), radius_h = offset_radius * (h + 1) / 8
    # metres at horizon step h (0.5 s ... 4 s), so refinement cannot leave the anchor's corridor
    offset_radius: float = 5.0
    # DDIM steps after the first: the residual base of the first decoder layer. "anchor": the
    # refined anchor, as in training. With t_start 20 the DDIM update keeps x_10 ~ 0.34 x0 +
    # 0.66 anchor + noise (eps_hat absorbs anchor - x0), so the query still sits at the anchor
    # and "anchor" is the consistent base; "previous" (the previous x0) adds anchor-relative
    # offsets to x0. Measured (benchmarks/ddim_later_step.py, held-out navtrain, tiny and
    # all-off): selected-plan ADE equal within 0.3 %, best-of-K ADE 3-5 % worse with "previous".
    later_step_base: str = "anchor"
    # heading of the poses: "head", a tanh * pi output trained with a wrapped-angle L1;
    # "xy", the direction of the xy differences (held where the step is shorter than 5 cm)
    heading: str = "head"
    mode_loss: str = "bce"  # "bce" (FlowDrive eq. 10), "focal" (DiffusionDrive), "ce" (softmax)
    focal_gamma: float = 2.0  # sigmoid focal loss parameters (DiffusionDrive)
    focal_alpha: float = 0.25
    # the plan driven among the N candidates: "argmax" (the most confident, DiffusionDrive's
    # rule) or "blend" (their score^(1/T)-weighted mean, steadier from frame to frame for EC);
    # predict/selection.py; SELECTIONS
    selection: str = "argmax"
    selection_temperature: float = 2.0


@dataclass
class LossWeights:
    """Lambda weights of FlowDrive eq. 9-13. The paper does not print them; these are
    DiffusionDrive's effective weights (trajectory_weight 12 x cls 10 / reg 8 per decoder layer,
    BEV 14, agent cls 10, box 1: planner_designs.md 1.5), anchor and flow ours."""

    traj: float = 96.0  # lambda_traj, L1 on the positive mode
    mode: float = 120.0  # lambda_mode, focal/BCE on the mode scores
    anchor: float = 12.0  # lambda_anchor, L1 of the positive refined anchor (eq. 11)
    anchor_offset: float = 1.0  # light L1 (metres, mean over all K modes) on the eq. 5 offsets
    flow: float = 10.0  # eq. 12 (lambda_traj in the paper; separate here so it can be tuned)
    seg: float = 14.0  # lambda_seg, BEV semantic CE
    det_cls: float = 10.0  # agent BCE
    det_box: float = 1.0  # agent box L1
    # L1 of the plan the "blend" selection drives (the last decoder layer's candidates weighted
    # by score^(1/T), losses.blended_plan) to the GT. Not in the paper (eq. 10 trains only the
    # positive mode, so the other candidates, which the blend also drives, are never pulled to
    # the GT); 0 = off. Needs planner.selection = "blend"
    driven: float = 0.0
    # L1 of the third difference of every last-layer candidate's xy (losses.jerk_l1): smooth
    # candidates for the jerk term of EC. Not in the paper; 0 = off
    smooth: float = 0.0
    # CE weight per BEV class (background, road, walkway, centerline, static, vehicle,
    # pedestrian); [] = uniform, as TransFuser. Thin and rare classes (centerline 4.9 %, vehicle
    # 1.5 % of the demo world's pixels) are never predicted under uniform weights
    seg_class_weights: tuple[float, ...] = ()


@dataclass
class ModelConfig:
    kind: str = "flowdrive"  # a learned planner (planners.LEARNED): flowdrive, transfuser, ego-mlp
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    flow: FlowConfig = field(default_factory=FlowConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    loss: LossWeights = field(default_factory=LossWeights)

    def validate(self) -> None:
        for name in ("perception", "flow", "planner"):
            check_numbers(getattr(self, name), f"model.{name}")
        loss = self.loss
        scalars = [f.name for f in dataclasses.fields(loss) if f.name != "seg_class_weights"]
        check_numbers(loss, "model.loss", non_negative=scalars)
        weights, classes = loss.seg_class_weights, self.perception.num_bev_classes
        if weights and (len(weights) != classes or min(weights) <= 0):
            raise ConfigError(f"model.loss.seg_class_weights: one weight > 0 per BEV class "
                              f"({classes}), or [] for uniform")  # fmt: skip
        if self.kind not in LEARNED:
            raise ConfigError(f"model.kind {self.kind!r} is not one of {LEARNED}")
        p = self.perception
        if len(p.widths) != 4 or len(p.image_depths) != 4 or len(p.lidar_depths) != 4:
            raise ConfigError("perception.widths/image_depths/lidar_depths need 4 stages")
        if p.d_model % p.num_heads or min(p.widths) % p.gpt_heads:
            raise ConfigError("d_model must divide by num_heads and widths by gpt_heads")
        if p.source not in PERCEPTION_SOURCES:
            raise ConfigError(f"perception.source must be one of {PERCEPTION_SOURCES}")
        if not 0 <= p.lidar_history <= 3:
            raise ConfigError("perception.lidar_history must be 0-3 (earlier sweeps in a scene)")
        if p.lidar_hw[0] % 32 or p.lidar_hw[1] % 32 or p.camera_hw[0] % 32:
            raise ConfigError("camera_hw height and lidar_hw must be multiples of 32")
        pl = self.planner
        if not 0 < pl.infer_t_start < pl.num_train_timesteps or pl.infer_steps < 1:
            raise ConfigError("planner.infer_t_start must be in (0, T) and infer_steps >= 1")
        if pl.infer_t_start % pl.infer_steps:
            raise ConfigError("planner.infer_t_start must divide by infer_steps (DDIM stride)")
        if pl.mode_loss not in ("bce", "focal", "ce"):
            raise ConfigError("planner.mode_loss must be 'bce', 'focal' or 'ce'")
        if pl.positive not in POSITIVES:
            raise ConfigError(f"planner.positive must be one of {POSITIVES}")
        if pl.selection not in SELECTIONS or pl.selection_temperature <= 0:
            raise ConfigError(f"planner.selection must be one of {SELECTIONS}, "
                              "planner.selection_temperature > 0")  # fmt: skip
        if self.loss.driven > 0 and pl.selection != "blend":
            raise ConfigError("model.loss.driven > 0 trains the blended plan: it needs "
                              "planner.selection = 'blend'")  # fmt: skip
        if pl.later_step_base not in ("previous", "anchor"):
            raise ConfigError("planner.later_step_base must be 'previous' or 'anchor'")
        if pl.heading not in ("head", "xy"):
            raise ConfigError("planner.heading must be 'head' or 'xy'")
        if pl.offset_radius <= 0:
            raise ConfigError("planner.offset_radius must be > 0 (metres at 4 s)")
        if pl.residual_base not in ("anchor", "noisy"):
            raise ConfigError("planner.residual_base must be 'anchor' or 'noisy'")
        if not 0 < pl.train_t_max <= pl.num_train_timesteps:
            raise ConfigError("planner.train_t_max must be in (0, num_train_timesteps]")


def from_dict(cls: type, values: dict[str, Any], where: str = "") -> Any:
    """Build a (nested) config dataclass from a plain dict; unknown keys are a ConfigError."""
    hints = get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(values) - names
    if unknown:
        raise ConfigError(f"{where or cls.__name__}: unknown keys {sorted(unknown)}")
    values = check_field_types(cls, values, where or cls.__name__)
    kwargs: dict[str, Any] = {}
    for key, value in values.items():
        hint = hints[key]
        if dataclasses.is_dataclass(hint):
            if not isinstance(value, dict):
                raise ConfigError(f"{where}: {key} must be a table, not {type(value).__name__}")
            kwargs[key] = from_dict(hint, dict(value), f"{where}.{key}" if where else key)
        elif isinstance(value, list):
            kwargs[key] = tuple(value)
        else:
            kwargs[key] = value
    return cls(**kwargs)


def to_dict(config: Any) -> dict[str, Any]:
    """Plain nested dict (tuples become lists) for TOML and checkpoints."""

    def plain(value: Any) -> Any:
        if isinstance(value, tuple | list):
            return [plain(v) for v in value]
        if isinstance(value, dict):
            return {k: plain(v) for k, v in value.items()}
        return value

    return plain(dataclasses.asdict(config))
