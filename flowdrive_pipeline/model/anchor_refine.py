"""Flow-aware anchor refinement (FlowDrive Sec. 3.3, eq. 5).

    A~0 = MLP(E_flow(F_flow), E_ego(F_ego, F_flow)) + A

E_flow: global average pooling over the flow tokens, flattened (B, D). E_ego: a transformer
encoder over [ego-status token; flow tokens], read out at the ego token (B, D). The MLP maps the
concatenation to K x 8 x 2 offsets in metres; its last layer starts at zero so training starts
from the K-Means anchors. With the flow module switched off, the BEV tokens of the perception
take the place of F_flow (there is no F_flow to attend to).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from flowdrive_pipeline.model.config import NUM_POSES, STATUS_DIM


class AnchorRefiner(nn.Module):
    def __init__(self, d_model: int, num_heads: int, ffn_dim: int, num_anchors: int, layers: int):
        super().__init__()
        self.num_anchors = num_anchors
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

    def forward(self, anchors: Tensor, status: Tensor, flow_tokens: Tensor) -> Tensor:
        """anchors (K, 8, 2) m, status (B, 8), flow_tokens (B, N, D) -> refined (B, K, 8, 2) m."""
        B = status.shape[0]
        e_flow = flow_tokens.mean(dim=1)  # E_flow: GAP + flatten (B, D)
        ego = self.ego_encoding(status).unsqueeze(1)  # (B, 1, D)
        e_ego = self.ego_encoder(torch.cat([ego, flow_tokens], dim=1))[:, 0]  # (B, D)
        offsets = self.mlp(torch.cat([e_flow, e_ego], dim=-1))  # (B, K*8*2)
        return anchors.unsqueeze(0) + offsets.view(B, self.num_anchors, NUM_POSES, 2)
