"""The planner's BEV point attention: projecting the samples equals sampling the projected map."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from flowdrive_pipeline.model.perception import BEV_RANGE_M
from flowdrive_pipeline.model.planner import BEVPointAttention


def test_point_attention_projects_samples_as_the_projected_map_would_be_sampled() -> None:
    torch.manual_seed(0)
    attn = BEVPointAttention(16).double()
    torch.nn.init.normal_(attn.point_weights.weight)  # not the uniform start: weigh the points
    query = torch.randn(2, 5, 16, dtype=torch.float64)
    xy = torch.randn(2, 5, 8, 2, dtype=torch.float64) * 25.0  # some beyond the 32 m border
    xy[0, 0, 0] = torch.tensor([40.0, -50.0], dtype=torch.float64)
    bev = torch.randn(2, 16, 12, 12, dtype=torch.float64, requires_grad=True)
    ours = attn(query, xy, bev)
    # the map projected first, then sampled (the order of the definition)
    grid = (xy.flip(-1) / BEV_RANGE_M).clamp(-1.0, 1.0)
    samples = F.grid_sample(attn.value_proj(bev), grid, mode="bilinear", padding_mode="border",
                            align_corners=False).permute(0, 2, 3, 1)  # fmt: skip
    w = attn.point_weights(query).softmax(dim=-1)
    reference = attn.out(torch.einsum("bkpd,bkp->bkd", samples, w))
    torch.testing.assert_close(ours, reference, rtol=1e-12, atol=1e-12)
    upstream = torch.randn_like(ours)
    grads = [torch.autograd.grad((y * upstream).sum(), [bev, attn.value_proj.weight])
             for y in (ours, reference)]  # fmt: skip
    for a, b in zip(*grads, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-12)
