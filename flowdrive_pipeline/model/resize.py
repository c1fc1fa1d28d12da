"""Bilinear resizing as two small matrix products (`F.interpolate`'s weights, torch's BLAS speed).

`F.interpolate(x, size, mode="bilinear", align_corners=False)` is separable: each output row
is a 2-tap blend of input rows, each output column one of input columns. Written as
`W_h @ x @ W_w^T` with the (out, in) matrices of those blends, the forward and, above all, the
backward (torch's CPU `upsample_bilinear2d_backward` scatters one element at a time) run as
matrix products. The matrices are taken from `F.interpolate` itself (applied to an identity),
so the weights are torch's; the results agree with it up to float rounding.
"""

from __future__ import annotations

from functools import lru_cache

import torch
import torch.nn.functional as F
from torch import Tensor


@lru_cache(maxsize=64)
def _weights(n_in: int, n_out: int, dtype: torch.dtype) -> Tensor:
    eye = torch.eye(n_in, dtype=dtype).view(n_in, 1, n_in, 1)  # n_in unit images of one column
    blended = F.interpolate(eye, size=(n_out, 1), mode="bilinear", align_corners=False)
    return blended[:, 0, :, 0].T.contiguous()  # (n_out, n_in)


def bilinear_weights(n_in: int, n_out: int, like: Tensor) -> Tensor:
    """(n_out, n_in) 1-D weights of bilinear resizing (align_corners=False), dtype and device of
    `like`; each row sums to 1."""
    return _weights(n_in, n_out, like.dtype).to(like.device)


def resize_bilinear(x: Tensor, size: tuple[int, int]) -> Tensor:
    """`F.interpolate(x, size, mode="bilinear", align_corners=False)` of x (B, C, h, w) ->
    (B, C, H, W); x itself when the size is already `size`."""
    h, w = x.shape[-2:]
    H, W = size
    if (h, w) == (H, W):
        return x
    rows, cols = bilinear_weights(h, H, x), bilinear_weights(w, W, x)
    if H * w * (h + W) <= h * W * (w + H):  # multiply-adds of rows first vs columns first
        return (rows @ x) @ cols.T
    return rows @ (x @ cols.T)
