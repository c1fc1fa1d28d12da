"""The truncated DDPM / DDIM schedule (FlowDrive eq. 6-7)."""

from __future__ import annotations

import torch

from flowdrive_pipeline.model.diffusion import (
    DiffusionSchedule,
    denormalise_xy,
    inference_timesteps,
    normalise_xy,
)


def test_scaled_linear_schedule_values() -> None:
    s = DiffusionSchedule(1000)
    ab = s.alphas_cumprod
    assert ab.shape == (1000,)
    assert torch.isclose(ab[0], torch.tensor(1 - 1e-4), atol=1e-7)  # beta_0 = 1e-4
    assert (ab[1:] < ab[:-1]).all()
    # DiffusionDrive's inference noise at t = 8 is ~0.032 (planner_designs.md 1.3)
    assert abs(float((1 - ab[8]).sqrt()) - 0.032) < 0.002


def test_inference_timesteps_really_stride() -> None:
    # 20 -> 10 -> clean, not 20 -> 19 (DiffusionDrive issue #85)
    assert inference_timesteps(20, 2) == [(20, 10), (10, -1)]
    assert inference_timesteps(30, 3) == [(30, 20), (20, 10), (10, -1)]


def test_oracle_denoiser_recovers_trajectory_through_the_ddim_chain() -> None:
    s = DiffusionSchedule(1000)
    t = torch.arange(1, 9, dtype=torch.float32) * 0.5
    x0 = normalise_xy(torch.stack([5.0 * t, 0.3 * t**2], -1))[None]  # (1, 8, 2)
    eps = torch.randn(x0.shape, generator=torch.Generator().manual_seed(0))
    x_t = s.add_noise(x0, eps, torch.tensor([20]))
    assert (x_t - x0).abs().max() > 1e-3  # it is noisy
    (t0, t1), (t2, t3) = inference_timesteps(20, 2)
    x_mid = s.ddim_step(x_t, x0, t0, t1)  # an oracle predicting the true x0
    # the intermediate sample lies exactly at noise level t = 10 with the same eps
    expected_mid = s.add_noise(x0, eps, torch.tensor([10]))
    assert torch.allclose(x_mid, expected_mid, atol=1e-6)
    x_final = s.ddim_step(x_mid, x0, t2, t3)
    assert torch.allclose(x_final, x0, atol=1e-6)
    assert torch.allclose(denormalise_xy(x_final), denormalise_xy(x0), atol=1e-4)


def test_normalisation_round_trip_and_range() -> None:
    xy = torch.tensor([[-1.2, -20.0], [55.7, 26.0], [10.0, 0.0]])
    z = normalise_xy(xy)
    assert torch.allclose(z[0], torch.tensor([-1.0, -1.0]))
    assert torch.allclose(z[1], torch.tensor([1.0, 1.0]))
    assert torch.allclose(denormalise_xy(z), xy, atol=1e-5)
