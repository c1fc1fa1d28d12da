"""Motion-decoupled diffusion planner (FlowDrive Sec. 3.4, Sec. 4.2).

One decoder layer, for K noisy trajectory queries:
  h1 = BEV point attention (scene)           - cross-attention 1
  h2 = cross-attention to agent + ego queries - cross-attention 2
  h3 = FFN (projection into the latent space)
Motion decoupling: two learnable gating queries g1, g2 in R^{K x 3} (softmax over the 3
intermediate outputs h1..h3) build a mode feature and a trajectory feature; both are modulated by
the diffusion timestep (FiLM) and go to 2-layer MLP heads (mode score, trajectory). Without
decoupling both heads read the same h3, as in DiffusionDrive. Layers cascade as in DiffusionDrive:
each layer predicts offsets to the points it was given, the next layer starts from those (detached).

Residual base of the first layer (`planner.residual_base`): "noisy" adds the predicted offsets to
the noisy input points (DiffusionDrive); "anchor" adds them to the (refined) anchor of the mode,
so the x0 prediction is anchor + offset and the query noise does not leak into the output until
the network has learnt to cancel it (our choice for the CPU-budget presets; the noisy points still
form the query and the BEV sampling locations, and DDIM runs unchanged).

Gradient routing: the query points (embedding and BEV sampling locations) are given detached,
the residual base with its gradient, so the refined anchors learn from the trajectory loss
(through x0 = base + offset) and eq. 11, never from the mode loss.

Conditioning context of cross-attention 2: the agent queries, the ego query and, when the flow
module conditions the planner (`flow.condition_planner`), the flow tokens F_flow.

Heading (`planner.heading`): "head" predicts it (tanh * pi); "xy" takes the direction of the
xy differences from the ego origin, held where a step is shorter than HOLD_STEP_M (standstill).

BEV attention samples F_BEV at each waypoint with `grid_sample` (DiffusionDrive
GridSampleCrossBEVAttention), but with `padding_mode="border"`: waypoints beyond the +-32 m BEV
extent read the nearest border cell instead of zeros (DiffusionDrive's far-waypoint blind spot).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from flowdrive_pipeline.model.config import NUM_POSES, STATUS_DIM
from flowdrive_pipeline.model.diffusion import normalise_xy
from flowdrive_pipeline.model.perception import BEV_RANGE_M


def sine_embedding(x: Tensor, dim: int) -> Tensor:
    """Sinusoidal embedding of scalars (...,) -> (..., dim) (DDPM timestep / DAB-DETR points)."""
    half = dim // 2
    freq = torch.exp(-math.log(10000.0) * torch.arange(half, device=x.device) / half)
    angles = x.float()[..., None] * freq  # (..., dim/2)
    return torch.cat([angles.sin(), angles.cos()], dim=-1)


HOLD_STEP_M = 0.05  # shorter xy steps keep the previous heading (atan2 of noise otherwise)


def heading_from_xy(xy: Tensor) -> Tensor:
    """Heading of each pose from the xy differences: (..., 8, 2) m -> (..., 8) rad."""
    steps = torch.diff(xy, dim=-2, prepend=torch.zeros_like(xy[..., :1, :]))  # (..., 8, 2)
    angles = torch.atan2(steps[..., 1], steps[..., 0])  # (..., 8)
    moving = steps.norm(dim=-1) >= HOLD_STEP_M
    headings, previous = [], torch.zeros_like(angles[..., 0])
    for i in range(xy.shape[-2]):
        previous = torch.where(moving[..., i], angles[..., i], previous)
        headings.append(previous)
    return torch.stack(headings, dim=-1)


def mlp(d_in: int, d_hidden: int, d_out: int) -> nn.Sequential:
    """The 2-layer MLP used by every head."""
    return nn.Sequential(nn.Linear(d_in, d_hidden), nn.ReLU(), nn.Linear(d_hidden, d_out))


class LayerGate(nn.Module):
    """Learnable gating query g in R^{K x L}: per mode, a softmax mix of L intermediate features."""

    def __init__(self, num_modes: int, num_inputs: int = 3) -> None:
        super().__init__()
        self.logits = nn.Parameter(torch.zeros(num_modes, num_inputs))

    def weights(self) -> Tensor:
        return self.logits.softmax(dim=-1)  # (K, L), rows sum to 1

    def forward(self, features: list[Tensor]) -> Tensor:
        stacked = torch.stack(features, dim=-2)  # (B, K, L, D)
        return torch.einsum("bkld,kl->bkd", stacked, self.weights())


class BEVPointAttention(nn.Module):
    """Sample F_BEV at the 8 waypoints, weight the samples per query, project (cross-attn 1)."""

    def __init__(self, d_model: int) -> None:
        super().__init__()
        self.value_proj = nn.Conv2d(d_model, d_model, 1)
        self.point_weights = nn.Linear(d_model, NUM_POSES)
        nn.init.zeros_(self.point_weights.weight)
        self.out = nn.Linear(d_model, d_model)

    def forward(self, query: Tensor, xy: Tensor, bev: Tensor) -> Tensor:
        """query (B, K, D), xy (B, K, 8, 2) m, bev (B, D, H, W) -> (B, K, D).

        The 1x1 value projection is applied to the K x 8 samples, not to the H x W map it is
        sampled from: bilinear sampling with border padding mixes each channel with weights
        summing to 1, so it commutes with a per-pixel affine map (the same values, for
        K x 8 = 160 points instead of the 1,024 cells of a 32 x 32 F_BEV)."""
        # grid_sample: grid[..., 0] indexes columns (y), grid[..., 1] rows (x), in [-1, 1]
        grid = (xy.flip(-1) / BEV_RANGE_M).clamp(-1.0, 1.0)  # (B, K, 8, 2)
        samples = F.grid_sample(
            bev, grid, mode="bilinear", padding_mode="border", align_corners=False
        )  # (B, D, K, 8)
        weight = self.value_proj.weight.flatten(1)  # (D, D): the 1x1 conv as a linear map
        samples = samples.permute(0, 2, 3, 1)  # (B, K, 8, D)
        samples = F.linear(samples, weight, self.value_proj.bias)  # (B, K, 8, D)
        w = self.point_weights(query).softmax(dim=-1)  # (B, K, 8)
        return self.out(torch.einsum("bkpd,bkp->bkd", samples, w))


class Modulation(nn.Module):
    """Timestep modulation x * (1 + scale) + shift (DiffusionDrive ModulationLayer, FiLM)."""

    def __init__(self, d_model: int) -> None:
        super().__init__()
        self.film = nn.Sequential(nn.Mish(), nn.Linear(d_model, 2 * d_model))

    def forward(self, x: Tensor, time_emb: Tensor) -> Tensor:  # (B, K, D), (B, D)
        scale, shift = self.film(time_emb).unsqueeze(1).chunk(2, dim=-1)  # (B, 1, D) each
        return x * (1.0 + scale) + shift


class PlannerLayer(nn.Module):
    def __init__(
        self,
        d_model: int,
        heads: int,
        ffn_dim: int,
        num_modes: int,
        decouple: bool,
        heading: str = "head",
    ) -> None:
        super().__init__()
        self.heading = heading
        self.bev_attn = BEVPointAttention(d_model)
        self.ln1 = nn.LayerNorm(d_model)
        self.agent_attn = nn.MultiheadAttention(d_model, heads, batch_first=True)
        self.ln2 = nn.LayerNorm(d_model)
        self.ffn = mlp(d_model, ffn_dim, d_model)
        self.ln3 = nn.LayerNorm(d_model)
        self.decouple = decouple
        if decouple:
            self.mode_gate, self.traj_gate = LayerGate(num_modes), LayerGate(num_modes)
            self.mode_modulation = Modulation(d_model)
        self.traj_modulation = Modulation(d_model)
        self.mode_head = mlp(d_model, d_model, 1)
        self.traj_head = mlp(d_model, d_model, NUM_POSES * 3)

    def forward(
        self, query: Tensor, xy: Tensor, base: Tensor, scene: dict[str, Tensor], time_emb: Tensor
    ):
        """query (B, K, D), points xy and residual base (B, K, 8, 2) m -> scores (B, K),
        poses (B, K, 8, 3)."""
        h1 = self.ln1(query + self.bev_attn(query, xy, scene["bev_features"]))
        context = scene["planner_context"]  # (B, A+1[+N], D): agents, ego[, flow tokens]
        h2 = self.ln2(h1 + self.agent_attn(h1, context, context, need_weights=False)[0])
        h3 = self.ln3(h2 + self.ffn(h2))
        if self.decouple:
            mode_feat = self.mode_modulation(self.mode_gate([h1, h2, h3]), time_emb)
            traj_feat = self.traj_modulation(self.traj_gate([h1, h2, h3]), time_emb)
        else:  # DiffusionDrive: one shared, modulated feature for both heads
            mode_feat = traj_feat = self.traj_modulation(h3, time_emb)
        scores = self.mode_head(mode_feat).squeeze(-1)  # (B, K) logits
        out = self.traj_head(traj_feat).view(*xy.shape[:2], NUM_POSES, 3)
        poses_xy = base + out[..., :2]  # x0 = base + predicted offsets
        if self.heading == "xy":
            heading = heading_from_xy(poses_xy).unsqueeze(-1)  # (B, K, 8, 1)
        else:
            heading = out[..., 2:].tanh() * math.pi
        return scores, torch.cat([poses_xy, heading], dim=-1)


class DiffusionPlanner(nn.Module):
    """tau_theta (eq. 8): noisy anchors (B, K, 8, 2) m + timestep -> per-layer (scores, poses)."""

    def __init__(
        self,
        d_model: int,
        heads: int,
        ffn_dim: int,
        num_modes: int,
        layers: int,
        decouple: bool,
        heading: str = "head",
    ) -> None:
        super().__init__()
        self.d_model = d_model
        point_dim = 2 * (d_model // 4)  # sine features per waypoint (x and y halves)
        self.anchor_encoder = mlp(NUM_POSES * point_dim, d_model, d_model)
        self.time_mlp = nn.Sequential(
            nn.Linear(d_model, 4 * d_model), nn.Mish(), nn.Linear(4 * d_model, d_model)
        )
        self.status_encoding = nn.Linear(STATUS_DIM, d_model)
        self.layers = nn.ModuleList(
            PlannerLayer(d_model, heads, ffn_dim, num_modes, decouple, heading)
            for _ in range(layers)
        )

    def embed_points(self, xy: Tensor) -> Tensor:
        """(B, K, 8, 2) m -> (B, K, D): sine of normalised coordinates, MLP."""
        z = normalise_xy(xy) * math.pi * 100.0  # spread [-1, 1] over the embedding frequencies
        emb = sine_embedding(z, self.d_model // 4)  # (B, K, 8, 2, D/4)
        return self.anchor_encoder(emb.flatten(2))

    def forward(
        self, noisy_xy: Tensor, t: Tensor, scene: dict[str, Tensor], anchor_xy: Tensor | None = None
    ):
        """Per layer (scores, poses). The first layer's offsets are added to `anchor_xy` when
        given (residual base "anchor"), else to the noisy points (DiffusionDrive). The query
        path reads `noisy_xy` detached; the base keeps its gradient."""
        # trajectory queries: the noisy points, conditioned on the ego (TransFuser ego query and
        # the ego status directly, so the mode head sees the speed from the first step)
        ego = scene["ego_query"] + self.status_encoding(scene["status"]).unsqueeze(1)  # (B, 1, D)
        xy = noisy_xy.detach()  # no mode-loss gradient into the (refined) anchors
        query = self.embed_points(xy) + ego  # (B, K, D)
        time_emb = self.time_mlp(sine_embedding(t, self.d_model))  # (B, D)
        outputs = []
        base = noisy_xy if anchor_xy is None else anchor_xy
        for layer in self.layers:
            scores, poses = layer(query, xy, base, scene, time_emb)
            outputs.append((scores, poses))
            xy = base = poses[..., :2].detach()  # DiffusionDrive cascade: pass the points only
        return outputs
