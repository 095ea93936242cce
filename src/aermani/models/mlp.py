"""DNN baseline (Neural-Lander style, Shi et al. 2019): a ReLU MLP on the current frame
(zeta_t, tau_{t-1}) predicting the whole horizon H_t..H_{t+S-1} in one shot.

Every linear layer is spectrally normalized (largest singular value 1) and followed by a fixed
gain, so the network's Lipschitz constant (in normalized units) is at most ``lipschitz``: the
property Neural-Lander relies on for closed-loop stability.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn.utils.parametrizations import spectral_norm as _spectral_norm

from aermani.models.base import ResidualModel, WindowSpec


class _ScaledLinear(nn.Module):
    """gain * (W x) + b with W spectrally normalized: Lipschitz constant <= gain."""

    def __init__(self, d_in: int, d_out: int, gain: float, use_sn: bool):
        super().__init__()
        self.linear = nn.Linear(d_in, d_out)
        if use_sn:
            _spectral_norm(self.linear)
        self.gain = float(gain)

    def forward(self, x):
        return self.gain * self.linear(x)


class MLPResidual(ResidualModel):
    name = "mlp"
    probabilistic = False
    trainable = True
    use_ema = True

    def __init__(
        self,
        spec: WindowSpec,
        hidden: list[int] | tuple[int, ...] = (256, 256, 256),
        spectral_norm: bool = True,
        lipschitz: float = 8.0,
    ):
        hidden = [int(h) for h in hidden]
        if not hidden or min(hidden) < 1:
            raise ValueError(f"hidden must be a non-empty list of positive widths, got {hidden}")
        if not lipschitz > 0:
            raise ValueError(f"lipschitz must be > 0, got {lipschitz}")
        super().__init__(spec, hidden=hidden, spectral_norm=bool(spectral_norm), lipschitz=float(lipschitz))
        sizes = [spec.frame_dim, *hidden, spec.horizon * spec.h_dim]
        # Split the total bound evenly: the product of per-layer gains equals `lipschitz`.
        gain = float(lipschitz) ** (1.0 / (len(sizes) - 1)) if spectral_norm else 1.0
        layers: list[nn.Module] = []
        for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
            layers.append(_ScaledLinear(a, b, gain, bool(spectral_norm)))
            if i < len(sizes) - 2:
                layers.append(nn.ReLU())
        self.net = nn.Sequential(*layers)

    def linear_layers(self) -> list[nn.Linear]:
        return [m.linear for m in self.net if isinstance(m, _ScaledLinear)]

    def predict(self, frames: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        out = self.net(frames[:, -1])
        return out.view(frames.shape[0], self.spec.horizon, self.spec.h_dim)

    def loss(self, frames: torch.Tensor, H: torch.Tensor) -> dict[str, torch.Tensor]:
        mse = torch.mean((self.predict(frames) - H) ** 2)
        return {"loss": mse, "mse": mse.detach()}
