"""Perception (FlowDrive Sec. 3.1): TransFuser BEV features, ego/agent queries, auxiliary heads.

Grid conventions (navsim transfuser_features.py): the LiDAR BEV raster is (1, 256, 256) with
axis 0 = x and axis 1 = y, both over [-32, 32] m, so the BEV feature map F_BEV (B, C, H, W) has
rows along x and columns along y. The BEV semantic target (128, 256) covers the front half
x in [0, 32] m and y in [-32, 32] m, 0.25 m per pixel.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from flowdrive_pipeline.model.config import STATUS_DIM, PerceptionConfig
from flowdrive_pipeline.model.fusion import TransFuserBackbone
from flowdrive_pipeline.model.resize import resize_bilinear

BEV_RANGE_M = 32.0  # LiDAR BEV half extent (navsim lidar_min/max_x/y)
SEMANTIC_HW = (128, 256)  # navsim bev_semantic_map (H, W)
# ImageNet statistics: the camera is normalised as a timm/torchvision ResNet expects
_MEAN = (0.485, 0.456, 0.406)
_STD = (0.229, 0.224, 0.225)


def lidar_input(batch: dict[str, Tensor], cfg: PerceptionConfig) -> Tensor:
    """(B, 1 + lidar_history, H, W): the current LiDAR BEV, then the `lidar_history` most
    recent earlier sweeps (already moved into the current ego frame by the cache)."""
    if cfg.lidar_history == 0:
        return batch["lidar_bev"]
    history = batch["lidar_history"][:, -cfg.lidar_history :]  # (B, k, H, W), oldest first
    return torch.cat([batch["lidar_bev"], history.flip(1)], dim=1)  # current, t-1, t-2, ...


def prepare_inputs(camera: Tensor, lidar: Tensor, cfg: PerceptionConfig) -> tuple[Tensor, Tensor]:
    """uint8 camera (B, 3, 256, 1024) and LiDAR (B, C, 256, 256) -> model resolution floats.

    The input resolution is a parameter: the camera is bilinearly resized to `camera_hw`, the
    LiDAR histogram average-pooled to `lidar_hw` (keeps point density meaningful). Both come out
    channels-last (NHWC strides), the layout the backbone's weights are kept in (`build_model`).
    """
    cam = camera.float() / 255.0
    if cam.shape[-2:] != cfg.camera_hw:
        cam = F.interpolate(cam, size=cfg.camera_hw, mode="bilinear", antialias=True)
    mean = cam.new_tensor(_MEAN).view(1, 3, 1, 1)
    std = cam.new_tensor(_STD).view(1, 3, 1, 1)
    cam = (cam - mean) / std  # (B, 3, Hc, Wc)
    lid = lidar.float()
    if lid.shape[-2:] != cfg.lidar_hw:
        lid = F.adaptive_avg_pool2d(lid, cfg.lidar_hw)  # (B, 1, Hl, Wl)
    nhwc = torch.channels_last
    return cam.contiguous(memory_format=nhwc), lid.contiguous(memory_format=nhwc)


POSITION_SCALE = 64.0  # normalised coordinate x this = radians at the highest frequency


def sine_position_2d(h: int, w: int, dim: int) -> Tensor:
    """Fixed 2-D sinusoidal embedding (h*w, dim) for flattened feature-map tokens.

    Positions are normalised cell centres, (i + 0.5) / h and (j + 0.5) / w in (0, 1), so grids
    of different sizes over the same extent agree: query (15, 15) of a 16x16 grid matches memory
    cells (30..31, 30..31) of a 32x32 grid, not its centre (integer indices would).
    """
    quarter = dim // 4
    freq = torch.exp(-math.log(10000.0) * torch.arange(quarter) / max(quarter, 1))
    ys, xs = torch.meshgrid(
        (torch.arange(h).float() + 0.5) / h, (torch.arange(w).float() + 0.5) / w, indexing="ij"
    )
    parts = []
    for coord in (ys.flatten(), xs.flatten()):
        angles = coord[:, None] * POSITION_SCALE * freq[None]  # (h*w, dim/4)
        parts += [angles.sin(), angles.cos()]
    emb = torch.cat(parts, dim=1)  # (h*w, 4*quarter)
    return F.pad(emb, (0, dim - emb.shape[1]))


class AgentHead(nn.Module):
    """Per agent query: box (x, y, heading, length, width), with `velocity` also (vx, vy) m/s,
    and an existence logit (TransFuser)."""

    def __init__(self, d_model: int, velocity: bool = False) -> None:
        super().__init__()
        self.box_dim = 7 if velocity else 5
        self.mlp = nn.Sequential(
            nn.Linear(d_model, d_model), nn.ReLU(), nn.Linear(d_model, self.box_dim + 1)
        )

    def forward(self, agent_queries: Tensor) -> tuple[Tensor, Tensor]:
        out = self.mlp(agent_queries)  # (B, A, box_dim + 1)
        xy = out[..., :2].tanh() * BEV_RANGE_M  # navsim: xy = tanh * 32
        heading = out[..., 2:3].tanh() * math.pi
        size = F.softplus(out[..., 3:5])
        parts = [xy, heading, size, out[..., 5 : self.box_dim]]  # velocity: linear, m/s
        return torch.cat(parts, dim=-1), out[..., self.box_dim]  # (B, A, box_dim), (B, A)


class Perception(nn.Module):
    """Sensors -> F_BEV, BEV tokens, the ego query, agent queries and the auxiliary outputs."""

    def __init__(self, cfg: PerceptionConfig) -> None:
        super().__init__()
        self.cfg = cfg
        d = cfg.d_model
        self.backbone = TransFuserBackbone(cfg)
        c5_hw = (cfg.lidar_hw[0] // 32, cfg.lidar_hw[1] // 32)
        self.c5_proj = nn.Conv2d(cfg.widths[-1], d, 1)
        self.status_encoding = nn.Linear(STATUS_DIM, d)
        self.register_buffer("token_pos", sine_position_2d(*c5_hw, d), persistent=False)
        self.status_pos = nn.Parameter(torch.zeros(1, 1, d))
        # ego + vehicle + pedestrian queries
        self.queries = nn.Parameter(torch.randn(1 + cfg.num_agents + cfg.num_pedestrians, d) * 0.02)
        layer = nn.TransformerDecoderLayer(
            d, cfg.num_heads, cfg.ffn_dim, cfg.dropout, batch_first=True
        )
        self.decoder = nn.TransformerDecoder(layer, cfg.decoder_layers)
        self.semantic_head = nn.Sequential(
            nn.Conv2d(cfg.bev_channels, cfg.bev_channels, 3, padding=1),
            nn.ReLU(),
            nn.Conv2d(cfg.bev_channels, cfg.num_bev_classes, 1),
        )
        self.agent_head = AgentHead(d, cfg.agent_velocity)
        self.pedestrian_head = AgentHead(d, cfg.agent_velocity) if cfg.num_pedestrians else None

    def forward(self, batch: dict[str, Tensor]) -> dict[str, Tensor]:
        camera, lidar = prepare_inputs(batch["camera"], lidar_input(batch, self.cfg), self.cfg)
        c5, bev_map = self.backbone(camera, lidar)  # (B, C5, h5, w5), (B, Cb, H, W)
        B = c5.shape[0]
        tokens = self.c5_proj(c5).flatten(2).transpose(1, 2) + self.token_pos  # (B, h5*w5, D)
        status = self.status_encoding(batch["status"]).unsqueeze(1) + self.status_pos  # (B, 1, D)
        memory = torch.cat([tokens, status], dim=1)  # (B, T, D)
        queries = self.decoder(self.queries.expand(B, -1, -1), memory)  # (B, 1+A+P, D)
        ego_query, agent_queries = queries[:, :1], queries[:, 1:]  # agents: vehicles, pedestrians
        vehicles = agent_queries[:, : self.cfg.num_agents]
        agent_boxes, agent_logits = self.agent_head(vehicles)
        extra = {}
        if self.pedestrian_head is not None:
            boxes, logits = self.pedestrian_head(agent_queries[:, self.cfg.num_agents :])
            extra = {"pedestrian_boxes": boxes, "pedestrian_logits": logits}  # (B, P, 5|7)
        return {**extra,
            "bev_map": bev_map,  # (B, Cb, H, W) rows = x, cols = y over [-32, 32] m
            "bev_tokens": memory,  # (B, T, D)
            "ego_query": ego_query,  # (B, 1, D)
            "agent_queries": agent_queries,  # (B, A+P, D)
            "agent_boxes": agent_boxes,  # (B, A, 5)
            "agent_logits": agent_logits,  # (B, A)
            "bev_semantic_logits": self.semantic_logits(bev_map),  # (B, 7, 128, 256)
        }

    def semantic_logits(self, bev_map: Tensor) -> Tensor:
        """Front half (x >= 0) of F_BEV upsampled to the navsim semantic map (B, 7, 128, 256)."""
        front = bev_map[:, :, bev_map.shape[2] // 2 :]  # (B, Cb, H/2, W) rows x in [0, 32)
        logits = self.semantic_head(front)
        logits = resize_bilinear(logits, SEMANTIC_HW)  # F.interpolate bilinear, as matmuls
        return logits  # row i = x in [i, i+1) * 0.25 m, as cache/targets.py paints the target
