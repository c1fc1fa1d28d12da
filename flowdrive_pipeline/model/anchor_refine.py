"""Flow-aware anchor refinement (FlowDrive Sec. 3.3, eq. 5).

    A~0 = MLP(E_flow(F_flow), E_ego(F_ego, F_flow)) + A

E_flow: global average pooling over the flow tokens, flattened (B, D). E_ego: a transformer
encoder over [ego-status token; flow tokens], read out at the ego token (B, D). The MLP maps the
concatenation to K x 8 x 2 raw offsets; its last layer starts at zero so training starts
from the K-Means anchors. The offsets are bounded, radius_h * tanh(raw) with a radius growing
linearly with the horizon (`planner.offset_radius` metres at 4 s): every refined anchor stays in
its K-Means anchor's corridor, so a mode keeps its meaning (the paper bounds nothing; unbounded
offsets of the modes eq. 11 does not supervise drift freely). A light L1 on the offsets of all
K modes (`loss.anchor_offset`) keeps the unsupervised ones near their anchors. With the flow
module switched off, the BEV tokens of the perception take the place of F_flow.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from flowdrive_pipeline.model.config import NUM_POSES, STATUS_DIM


class AnchorRefiner(nn.Module):
    def __init__(
        self,
        d_model: int,
        num_heads: int,
        ffn_dim: int,
        num_anchors: int,
        layers: int,
        offset_radius: float,
    ) -> None:
        super().__init__()
        self.num_anchors = num_anchors
        steps = torch.arange(1, NUM_POSES + 1, dtype=torch.float32) / NUM_POSES
        self.register_buffer("radius", (offset_radius * steps).view(NUM_POSES, 1), persistent=False)
        self.ego_encoding = nn.Linear(STATUS_DIM, d_model)  # F_ego token
        layer = nn.TransformerEncoderLayer(d_model, num_heads, ffn_dim, 0.0, batch_first=True)
        self.ego_encoder = nn.TransformerEncoder(layer, layers)  # E_ego
        self.mlp = nn.Sequential(
            nn.Linear(2 * d_model, d_model),
            nn.ReLU(),
            nn.Linear(d_model, num_anchors * NUM_POSES * 2),
        )
        nn.init.zeros_(self.mlp[-1].weight)
        nn.init.zeros_(self.mlp[-1].bias)

    def offsets(self, status: Tensor, flow_tokens: Tensor) -> Tensor:
        """status (B, 8), flow_tokens (B, N, D) -> bounded offsets (B, K, 8, 2) m."""
        B = status.shape[0]
        e_flow = flow_tokens.mean(dim=1)  # E_flow: GAP + flatten (B, D)
        ego = self.ego_encoding(status).unsqueeze(1)  # (B, 1, D)
        e_ego = self.ego_encoder(torch.cat([ego, flow_tokens], dim=1))[:, 0]  # (B, D)
        raw = self.mlp(torch.cat([e_flow, e_ego], dim=-1))  # (B, K*8*2)
        return self.radius * raw.view(B, self.num_anchors, NUM_POSES, 2).tanh()

    def forward(self, anchors: Tensor, status: Tensor, flow_tokens: Tensor) -> Tensor:
        """anchors (K, 8, 2) m, status (B, 8), flow_tokens (B, N, D) -> refined (B, K, 8, 2) m
        (eq. 5)."""
        return anchors.unsqueeze(0) + self.offsets(status, flow_tokens)
