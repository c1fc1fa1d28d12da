"""TransFuser multi-stage fusion: GPT blocks over image + LiDAR tokens after every ResNet stage.

navsim transfuser_backbone.py: after each of the 4 stages, both feature maps are average-pooled
to a fixed token grid, concatenated, passed through a GPT (self-attention) stack, interpolated back
and added to each modality's features. Then an FPN-like top-down path turns the last LiDAR stage
into the BEV feature map F_BEV.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from flowdrive_pipeline.errors import ConfigError
from flowdrive_pipeline.model.backbone import build_backbone
from flowdrive_pipeline.model.config import PerceptionConfig
from flowdrive_pipeline.model.resize import resize_bilinear


class GPTBlock(nn.Module):
    """Pre-LN transformer block: self-attention + MLP, both residual (nanoGPT Block)."""

    def __init__(self, dim: int, heads: int, dropout: float) -> None:
        super().__init__()
        self.ln1 = nn.LayerNorm(dim)
        self.attn = nn.MultiheadAttention(dim, heads, dropout=dropout, batch_first=True)
        self.ln2 = nn.LayerNorm(dim)
        self.mlp = nn.Sequential(nn.Linear(dim, 4 * dim), nn.GELU(), nn.Linear(4 * dim, dim))

    def forward(self, x: Tensor) -> Tensor:  # (B, T, C)
        h = self.ln1(x)
        x = x + self.attn(h, h, h, need_weights=False)[0]
        return x + self.mlp(self.ln2(x))


class StageFusion(nn.Module):
    """One fusion stage: pool both maps to tokens, GPT, add the result back (TransFuser GPT)."""

    def __init__(self, dim: int, cfg: PerceptionConfig) -> None:
        super().__init__()
        self.image_hw, self.lidar_hw = cfg.image_anchor_hw, cfg.lidar_anchor_hw
        num_tokens = self.image_hw[0] * self.image_hw[1] + self.lidar_hw[0] * self.lidar_hw[1]
        self.pos = nn.Parameter(torch.zeros(1, num_tokens, dim))
        self.blocks = nn.Sequential(
            *[GPTBlock(dim, cfg.gpt_heads, cfg.dropout) for _ in range(cfg.gpt_layers)]
        )
        self.ln = nn.LayerNorm(dim)

    def forward(self, image: Tensor, lidar: Tensor) -> tuple[Tensor, Tensor]:
        B, C = image.shape[:2]
        img_tok = F.adaptive_avg_pool2d(image, self.image_hw).flatten(2)  # (B, C, Ti)
        lid_tok = F.adaptive_avg_pool2d(lidar, self.lidar_hw).flatten(2)  # (B, C, Tl)
        tokens = torch.cat([img_tok, lid_tok], dim=2).transpose(1, 2) + self.pos  # (B, T, C)
        tokens = self.ln(self.blocks(tokens))
        n_img = img_tok.shape[2]
        img_out = tokens[:, :n_img].transpose(1, 2).reshape(B, C, *self.image_hw)
        lid_out = tokens[:, n_img:].transpose(1, 2).reshape(B, C, *self.lidar_hw)
        image = image + resize_bilinear(img_out, image.shape[2:])  # F.interpolate bilinear
        lidar = lidar + resize_bilinear(lid_out, lidar.shape[2:])
        return image, lidar


class TransFuserBackbone(nn.Module):
    """Image + LiDAR ResNets with fusion after each stage; returns LiDAR C5 and the BEV map."""

    def __init__(self, cfg: PerceptionConfig) -> None:
        super().__init__()
        self.image_encoder = build_backbone(cfg.backbone, 3, cfg.widths, cfg.image_depths)
        self.lidar_encoder = build_backbone(
            "resnet", 1 + cfg.lidar_history, cfg.widths, cfg.lidar_depths
        )
        widths = self.lidar_encoder.widths
        if tuple(self.image_encoder.widths) != tuple(widths):
            raise ConfigError(
                f"image backbone widths {self.image_encoder.widths} must equal perception.widths "
                f"{widths} (the fusion adds tokens of both modalities per stage)"
            )
        self.fusions = nn.ModuleList(StageFusion(w, cfg) for w in widths)
        c5, bev = widths[-1], cfg.bev_channels
        # top-down path (TransFuser `top_down`): C5 (/32) -> BEV map at /4 of the LiDAR grid
        self.c5_conv = nn.Conv2d(c5, bev, 1)
        self.up_conv1 = nn.Conv2d(bev, bev, 3, padding=1)
        self.up_conv2 = nn.Conv2d(bev, bev, 3, padding=1)
        self.bev_hw = (cfg.lidar_hw[0] // 4, cfg.lidar_hw[1] // 4)

    def forward(self, camera: Tensor, lidar: Tensor) -> tuple[Tensor, Tensor]:
        """camera (B, 3, Hc, Wc), lidar (B, 1, Hl, Wl) ->
        C5 (B, C5, Hl/32, Wl/32), F_BEV (B, Cb, Hl/4, Wl/4)."""
        image = self.image_encoder.stem(camera)
        bev = self.lidar_encoder.stem(lidar)
        stages = zip(
            self.image_encoder.stages, self.lidar_encoder.stages, self.fusions, strict=True
        )
        for img_stage, lid_stage, fusion in stages:
            image, bev = fusion(img_stage(image), lid_stage(bev))
        c5 = bev  # (B, C5, Hl/32, Wl/32)
        x = self.c5_conv(c5).relu()
        x = resize_bilinear(x, (4 * x.shape[2], 4 * x.shape[3]))  # (B, Cb, Hl/8, Wl/8)
        x = self.up_conv1(x).relu()
        x = resize_bilinear(x, self.bev_hw)  # (B, Cb, Hl/4, Wl/4)
        return c5, self.up_conv2(x).relu()
