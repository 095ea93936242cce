"""DNN baseline (Neural-Lander style, Shi et al. 2019): a ReLU MLP on the current frame
(zeta_t, tau_{t-1}) predicting the whole horizon H_t..H_{t+S-1} in one shot.

Every linear layer is spectrally normalized (largest singular value 1) and followed by a fixed
gain, so the network's Lipschitz constant (in normalized units) is at most ``lipschitz``: the
property Neural-Lander relies on for closed-loop stability. Default 16, the smallest bound that
did not cost accuracy on a test law (docs/decisions.md, "MLP Lipschitz bound").
Training does ``n_power_iterations`` power-iteration steps per forward (cheap, but it lags a
weight that moves); switching to eval runs ``refresh_iters`` more so the bound evaluated and
deployed is tight.

residual="affine" (models/residual_form.py): the same net outputs, per horizon step, a (6+n) and a full (6+n)x(6+n)
B from the frame (zeta_t, tau_{t-1}), and H_hat_{t+k} = a_k + B_k tau_{t+k} with the logged command; the loss is the
same MSE on H.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn.utils.parametrizations import spectral_norm as _spectral_norm

from aermani.models.affine import check_tau, combine
from aermani.models.base import ResidualModel, WindowSpec
from aermani.models.mlp_config import MLPConfig


class _ScaledLinear(nn.Module):
    """gain * (W x) + b with W spectrally normalized: Lipschitz constant <= gain."""

    def __init__(self, d_in: int, d_out: int, gain: float, use_sn: bool, n_power_iterations: int):
        super().__init__()
        self.linear = nn.Linear(d_in, d_out)
        if use_sn:
            _spectral_norm(self.linear, n_power_iterations=n_power_iterations)
        self.gain = float(gain)

    @torch.no_grad()
    def refresh(self, n_iters: int) -> None:
        """Run the power iteration to (near) convergence on the current weight."""
        if hasattr(self.linear, "parametrizations"):
            sn = self.linear.parametrizations.weight[0]
            sn._power_method(self.linear.parametrizations.weight.original, n_iters)

    def forward(self, x):
        return self.gain * self.linear(x)


class MLPResidual(ResidualModel):
    name = "mlp"
    use_ema = True

    def __init__(self, spec: WindowSpec, config: MLPConfig | None = None):
        config = config or MLPConfig()
        super().__init__(spec, config)
        hidden, spectral_norm, lipschitz = config.hidden, config.spectral_norm, config.lipschitz
        n_power_iterations = config.n_power_iterations
        out = spec.horizon * spec.h_dim * (1 + spec.h_dim if config.residual == "affine" else 1)  # + B per step
        sizes = [spec.frame_dim, *hidden, out]
        # Split the total bound evenly: the product of per-layer gains equals `lipschitz`.
        gain = float(lipschitz) ** (1.0 / (len(sizes) - 1)) if spectral_norm else 1.0
        layers: list[nn.Module] = []
        for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
            layers.append(_ScaledLinear(a, b, gain, bool(spectral_norm), int(n_power_iterations)))
            if i < len(sizes) - 2:
                layers.append(nn.ReLU())
        self.net = nn.Sequential(*layers)

    def train(self, mode: bool = True):
        if not mode and self.training and self.config["refresh_iters"] > 0:
            for m in self.net:
                if isinstance(m, _ScaledLinear):
                    m.refresh(self.config["refresh_iters"])
        return super().train(mode)

    def linear_layers(self) -> list[nn.Linear]:
        return [m.linear for m in self.net if isinstance(m, _ScaledLinear)]

    def affine_terms(self, frames: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if not self.affine:
            return super().affine_terms(frames)
        n, S, D = frames.shape[0], self.spec.horizon, self.spec.h_dim
        out = self.net(frames[:, -1])
        return out[:, :S * D].view(n, S, D), out[:, S * D:].view(n, S, D, D)

    def predict(self, frames: torch.Tensor, generator: torch.Generator | None = None,
                tau: torch.Tensor | None = None) -> torch.Tensor:
        if self.affine:
            return combine(*self.affine_terms(frames), check_tau(tau, frames, self.spec.horizon, self.spec.h_dim))
        out = self.net(frames[:, -1])
        return out.view(frames.shape[0], self.spec.horizon, self.spec.h_dim)

    def loss(self, frames: torch.Tensor, H: torch.Tensor, tau: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        mse = torch.mean((self.predict(frames, tau=tau) - H) ** 2)
        return {"loss": mse, "mse": mse.detach()}
