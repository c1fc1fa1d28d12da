"""Flow Field Learning (FlowDrive Sec. 3.2, eq. 4).

F_BEV is downsampled by one strided conv ("a single downscale layer", Sec. 4.2); a set of
learnable queries cross-attends to it, then an FFN gives F_flow; a 1-layer MLP (a Linear per
query) decodes U_risk and U_lane.

Mapping queries to the field grid (our choice; the paper gives no H_f, W_f or N): the N queries
are the cells of a `query_hw` grid laid over the same BEV extent as the field targets, each with a
2-D sine position embedding, so query (i, j) "owns" that cell. The (2, qh, qw) prediction is then
bilinearly upsampled to the target grid (H_f, W_f) read from the data. The loss compares with the
standardised targets ((U - mean) / std, statistics stored in FlowConfig) so that U_lane's large
longitudinal term does not swamp U_risk.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from flowdrive_pipeline.model.config import FlowConfig
from flowdrive_pipeline.model.perception import sine_position_2d
from flowdrive_pipeline.model.resize import resize_bilinear


class FlowFieldHead(nn.Module):
    """F_BEV (B, D, H, W) -> F_flow tokens (B, N, D) and predicted fields (B, 2, Hf, Wf)."""

    def __init__(self, d_model: int, num_heads: int, ffn_dim: int, cfg: FlowConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.downscale = nn.Conv2d(d_model, d_model, 3, stride=2, padding=1)
        qh, qw = cfg.query_hw
        self.queries = nn.Parameter(torch.randn(qh * qw, d_model) * 0.02)
        self.register_buffer("query_pos", sine_position_2d(qh, qw, d_model), persistent=False)
        self.cross_attn = nn.MultiheadAttention(d_model, num_heads, batch_first=True)
        self.ln1 = nn.LayerNorm(d_model)
        self.ffn = nn.Sequential(
            nn.Linear(d_model, ffn_dim), nn.ReLU(), nn.Linear(ffn_dim, d_model)
        )
        self.ln2 = nn.LayerNorm(d_model)
        self.field_mlp = nn.Linear(d_model, 2)  # eq. 4: 1-layer MLP -> (U_risk, U_lane)

    def forward(self, bev_features: Tensor) -> tuple[Tensor, Tensor]:
        x = self.downscale(bev_features).relu()  # (B, D, H/2, W/2)
        B, D, h, w = x.shape
        memory = x.flatten(2).transpose(1, 2) + sine_position_2d(h, w, D).to(x)  # (B, h*w, D)
        q = (self.queries + self.query_pos).expand(B, -1, -1)  # (B, N, D)
        q = self.ln1(q + self.cross_attn(q, memory, memory, need_weights=False)[0])
        flow_tokens = self.ln2(q + self.ffn(q))  # F_flow (B, N, D)
        qh, qw = self.cfg.query_hw
        fields = self.field_mlp(flow_tokens).transpose(1, 2).reshape(B, 2, qh, qw)
        if tuple(self.cfg.field_hw) != (0, 0):
            fields = resize_bilinear(fields, tuple(self.cfg.field_hw))  # bilinear
        return flow_tokens, fields  # (B, N, D), (B, 2, Hf, Wf) standardised units

    def standardise(self, u_risk: Tensor, u_lane: Tensor) -> Tensor:
        """Targets (B, Hf, Wf) x 2 -> (B, 2, Hf, Wf) in the units the head predicts."""
        c = self.cfg
        return torch.stack(
            [(u_risk - c.risk_mean) / c.risk_std, (u_lane - c.lane_mean) / c.lane_std], 1
        )

    def destandardise(self, fields: Tensor) -> Tensor:
        """Predictions (B, 2, Hf, Wf) back to field units (for figures)."""
        c = self.cfg
        scale = fields.new_tensor([c.risk_std, c.lane_std]).view(1, 2, 1, 1)
        shift = fields.new_tensor([c.risk_mean, c.lane_mean]).view(1, 2, 1, 1)
        return fields * scale + shift
