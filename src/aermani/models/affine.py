"""The control-affine residual's arithmetic (model.config.residual=affine, models/residual_form.py), in normalized
units: H_n = a_n + B_n tau_n per horizon step, tau_n the logged command tau_{t+k} normalized by the frames'
tau_{j-1} statistics (the same signal one frame later). Shared by every model that offers the form."""

from __future__ import annotations

import torch


def check_tau(tau, frames: torch.Tensor, horizon: int, h_dim: int) -> torch.Tensor:
    """The normalized commands tau_t..tau_{t+S-1} (B, S, h_dim) an affine model is evaluated at; refuses None and
    another shape in one line."""
    want = (frames.shape[0], horizon, h_dim)
    if tau is None:
        raise ValueError("an affine residual (model.config.residual=affine) needs tau_t: pass tau (B, S, 6+n), the "
                         "logged commands over the horizon (normalized like the frames' tau_(t-1))")
    if tuple(tau.shape) != want:
        raise ValueError(f"tau must have shape {want} (B, S, 6+n), got {tuple(tau.shape)}")
    return tau.to(frames)


def combine(a: torch.Tensor, B: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
    """a + B tau per window and horizon step: a (B, S, D), B (B, S, D, D), tau (B, S, D) -> (B, S, D)."""
    return a + (B @ tau.unsqueeze(-1)).squeeze(-1)


def physical(a_n: torch.Tensor, B_n: torch.Tensor, normalizer) -> tuple[torch.Tensor, torch.Tensor]:
    """(a, B) in physical units, H = a + B tau, from the normalized terms: with H = h_mean + h_std H_n and
    tau_n = (tau - m) / s, B = diag(h_std) B_n diag(1/s) and a = h_mean + h_std a_n - B m."""
    d = normalizer.h_mean.shape[0]
    m, s = normalizer.frame_mean[2 * d:3 * d].to(a_n), normalizer.frame_std[2 * d:3 * d].to(a_n)
    h_std, h_mean = normalizer.h_std.to(a_n), normalizer.h_mean.to(a_n)
    B = h_std[:, None] * B_n / s[None, :]
    a = h_mean + h_std * a_n - (B @ m.unsqueeze(-1)).squeeze(-1)
    return a, B
