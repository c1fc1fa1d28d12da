"""Bilinear resizing by matrix products against F.interpolate: values and gradients."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from flowdrive_pipeline.model.resize import bilinear_weights, resize_bilinear


@pytest.mark.parametrize(
    ("shape", "size"),
    [((2, 7, 16, 32), (128, 256)),  # semantic logits, x8
     ((3, 2, 8, 8), (128, 128)),  # flow fields, x16
     ((2, 4, 8, 8), (4, 4)),  # a fusion stage sampled down
     ((1, 3, 5, 7), (12, 9))],  # non-integer ratios
)
@pytest.mark.parametrize("channels_last", [False, True])
def test_resize_matches_interpolate_and_its_gradient(shape, size, channels_last) -> None:
    g = torch.Generator().manual_seed(0)
    x = torch.randn(shape, generator=g, dtype=torch.float64)
    if channels_last:
        x = x.contiguous(memory_format=torch.channels_last)
    x.requires_grad_()
    upstream = torch.randn(*shape[:2], *size, generator=g, dtype=torch.float64)
    ours = resize_bilinear(x, size)
    torch_ = F.interpolate(x, size=size, mode="bilinear", align_corners=False)
    torch.testing.assert_close(ours, torch_, rtol=1e-12, atol=1e-12)
    grad_ours, = torch.autograd.grad((ours * upstream).sum(), x)
    grad_torch, = torch.autograd.grad((torch_ * upstream).sum(), x)
    torch.testing.assert_close(grad_ours, grad_torch, rtol=1e-12, atol=1e-12)


def test_weights_are_two_tap_blends_summing_to_one() -> None:
    w = bilinear_weights(4, 8, torch.zeros(()))  # x2: output 2 = 0.75 * input 1 + 0.25 * input 0
    assert w.shape == (8, 4)
    torch.testing.assert_close(w.sum(dim=1), torch.ones(8))
    assert (w > 0).sum(dim=1).max() <= 2
    torch.testing.assert_close(w[2], torch.tensor([0.25, 0.75, 0.0, 0.0]))
    torch.testing.assert_close(w[0], torch.tensor([1.0, 0.0, 0.0, 0.0]))  # clamped at the edge


def test_same_size_is_the_input() -> None:
    x = torch.randn(1, 2, 3, 4)
    assert resize_bilinear(x, (3, 4)) is x
