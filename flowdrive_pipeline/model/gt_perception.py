"""Ground-truth perception: the planner head fed what the cache knows instead of what the
sensors show (the bound that separates what perception costs from what imitation costs).

It returns what `Perception` returns to the planner (F_BEV, BEV tokens, the ego query, agent
queries), built from the cached ground truth only:
- F_BEV from a raster over x, y in [-32, 32] m at 0.5 m: the 7 BEV semantic classes one-hot
  plus the red-light raster in the front half (the cache paints those over x in [0, 32] m at
  0.25 m; pooled to 0.5 m: class shares per cell), and
  the vehicles' and pedestrians' boxes painted with their velocities (vx, vy) over the whole
  grid, through a small strided CNN to the sensor model's F_BEV size;
- agent queries: one token per vehicle (30) and pedestrian (16) box, an MLP of (x, y, cos, sin,
  length, width, vx, vy, class), the padding rows masked to a learned "no agent" token;
- the ego query: the TransFuser decoder over those tokens, the BEV tokens and the ego status.
No camera or LiDAR tensor is read.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from flowdrive_pipeline.model.config import STATUS_DIM, PerceptionConfig
from flowdrive_pipeline.model.perception import BEV_RANGE_M, SEMANTIC_HW, sine_position_2d
from flowdrive_pipeline.model.resize import resize_bilinear

RASTER_PX = 128  # 0.5 m over [-32, 32] m (a car covers ~ 9 x 4 cells)
AGENT_FEATURES = 9  # x, y, cos, sin, length, width, vx, vy, is_pedestrian
RASTER_CHANNELS = 7 + 1 + 3  # semantics one-hot, red light, occupancy + vx + vy


def agent_table(batch: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
    """(B, 46, 9) agent features (vehicles then pedestrians) and their (B, 46) validity."""
    parts, valid = [], []
    for prefix, labels, is_ped in (("agent", "agent_labels", 0.0),
                                   ("pedestrian", "pedestrian_labels", 1.0)):
        states, velocity = batch[f"{prefix}_states"], batch[f"{prefix}_velocity"]  # (B, N, 5|2)
        heading = states[..., 2:3]
        cls = torch.full_like(heading, is_ped)
        parts.append(torch.cat([states[..., :2] / BEV_RANGE_M, heading.cos(), heading.sin(),
                                states[..., 3:5], velocity / 10.0, cls], dim=-1))
        valid.append(batch[labels].bool())
    return torch.cat(parts, dim=1), torch.cat(valid, dim=1)


def paint_agents(table: Tensor, valid: Tensor, px: int = RASTER_PX) -> Tensor:
    """(B, 3, px, px) occupancy, vx, vy of the agents' boxes on the [-32, 32] m grid (rows x,
    columns y, as the LiDAR BEV): a cell is inside a box when its centre, in the box's frame,
    is within half its length and width (at least half a cell, so a pedestrian shows). Only the
    valid rows are painted (most of the 46 are padding), then gathered per scene."""
    B = valid.shape[0]
    scene, row = valid.nonzero(as_tuple=True)  # (M,), (M,)
    agents = table[scene, row]  # (M, 9)
    cell = 2 * BEV_RANGE_M / px
    centres = (torch.arange(px, device=table.device) + 0.5) * cell - BEV_RANGE_M  # (px,)
    gx, gy = torch.meshgrid(centres, centres, indexing="ij")  # (px, px) x along rows
    a = agents[:, :, None, None]  # (M, 9, 1, 1)
    dx, dy = gx - a[:, 0] * BEV_RANGE_M, gy - a[:, 1] * BEV_RANGE_M  # (M, px, px)
    along, across = dx * a[:, 2] + dy * a[:, 3], -dx * a[:, 3] + dy * a[:, 2]
    half_l, half_w = (a[:, 4] / 2).clamp(min=cell / 2), (a[:, 5] / 2).clamp(min=cell / 2)
    inside = ((along.abs() <= half_l) & (across.abs() <= half_w)).float()  # (M, px, px)
    count = table.new_zeros(B, px, px).index_add_(0, scene, inside)  # boxes per cell
    vx = table.new_zeros(B, px, px).index_add_(0, scene, inside * a[:, 6])
    vy = table.new_zeros(B, px, px).index_add_(0, scene, inside * a[:, 7])
    per_box = count.clamp(min=1.0)
    return torch.stack([(count > 0).to(table), vx / per_box, vy / per_box], dim=1)


def ground_truth_raster(batch: dict[str, Tensor], num_classes: int) -> Tensor:
    """(B, 11, 128, 128): semantics one-hot + red light (front half), agents (whole grid)."""
    semantic = F.one_hot(batch["bev_semantic"].long(), num_classes).permute(0, 3, 1, 2).float()
    front = torch.cat([semantic, batch["red_light"].float().unsqueeze(1)], dim=1)  # (B, 8, 128, W)
    if front.shape[-2:] != SEMANTIC_HW:
        raise ValueError(f"BEV semantics must be {SEMANTIC_HW}, got {tuple(front.shape[-2:])}")
    front = F.avg_pool2d(front, 2)  # (B, 8, 64, 128) at 0.5 m
    B, C = front.shape[:2]
    full = front.new_zeros(B, C, RASTER_PX, RASTER_PX)
    full[:, :, RASTER_PX // 2 :] = front  # rows x in [0, 32) m are the front half
    table, valid = agent_table(batch)
    return torch.cat([full, paint_agents(table, valid)], dim=1)


class GroundTruthPerception(nn.Module):
    """Cached ground truth -> the planner's inputs, in `Perception`'s output layout."""

    def __init__(self, cfg: PerceptionConfig) -> None:
        super().__init__()
        self.cfg = cfg
        d, cb = cfg.d_model, cfg.bev_channels
        self.bev_hw = (cfg.lidar_hw[0] // 4, cfg.lidar_hw[1] // 4)  # the sensor model's F_BEV
        self.token_hw = (cfg.lidar_hw[0] // 32, cfg.lidar_hw[1] // 32)
        self.raster_encoder = nn.Sequential(  # 128 -> 64 -> 32 -> 16, then resized to bev_hw
            nn.Conv2d(RASTER_CHANNELS, cb, 5, stride=2, padding=2), nn.ReLU(),
            nn.Conv2d(cb, cb, 3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(cb, cb, 3, stride=2, padding=1), nn.ReLU(),
        )
        self.bev_out = nn.Conv2d(cb, cb, 3, padding=1)
        self.token_proj = nn.Conv2d(cb, d, 1)
        self.register_buffer("token_pos", sine_position_2d(*self.token_hw, d), persistent=False)
        self.agent_encoding = nn.Sequential(
            nn.Linear(AGENT_FEATURES, d), nn.ReLU(), nn.Linear(d, d)
        )
        self.no_agent = nn.Parameter(torch.zeros(1, 1, d))
        self.status_encoding = nn.Linear(STATUS_DIM, d)
        self.ego_query = nn.Parameter(torch.randn(1, 1, d) * 0.02)
        layer = nn.TransformerDecoderLayer(
            d, cfg.num_heads, cfg.ffn_dim, cfg.dropout, batch_first=True
        )
        self.decoder = nn.TransformerDecoder(layer, cfg.decoder_layers)

    def forward(self, batch: dict[str, Tensor]) -> dict[str, Tensor]:
        raster = ground_truth_raster(batch, self.cfg.num_bev_classes)  # (B, 11, 128, 128)
        x = self.raster_encoder(raster)  # (B, Cb, 16, 16)
        x = resize_bilinear(x, self.bev_hw)  # F.interpolate bilinear, as matmuls
        bev_map = self.bev_out(x).relu()  # (B, Cb, H, W)
        tokens = F.adaptive_avg_pool2d(self.token_proj(bev_map), self.token_hw)
        tokens = tokens.flatten(2).transpose(1, 2) + self.token_pos  # (B, T, D)
        table, valid = agent_table(batch)
        agents = torch.where(valid[..., None], self.agent_encoding(table), self.no_agent)
        status = self.status_encoding(batch["status"]).unsqueeze(1)  # (B, 1, D)
        memory = torch.cat([tokens, status], dim=1)  # (B, T + 1, D)
        B = memory.shape[0]
        ego = self.decoder(self.ego_query.expand(B, -1, -1), torch.cat([memory, agents], 1))
        return {
            "bev_map": bev_map,  # (B, Cb, H, W) rows = x, cols = y over [-32, 32] m
            "bev_tokens": memory,  # (B, T + 1, D)
            "ego_query": ego,  # (B, 1, D)
            "agent_queries": agents,  # (B, 46, D)
        }
