"""TCN regime encoder f_phi (paper section II-D, Implementation): the last L+1 frames -> r_t.

Two dilated Conv1d layers (kernel 3, 64 channels, dilations 1 and 2), GroupNorm, tanh, then a pooling
over time and a linear projection to the regime descriptor (32-D by default).

Padding is causal (left only), so output step j only sees frames <= j. Pooling is the mean over all
L+1 steps by default: the receptive field of the last step is only 1 + 2*(1+2) = 7 frames, shorter
than the default window (11 frames), and the mean lets every frame of the window inform r_t.
pool="last" takes the last step instead (the classic causal-TCN read-out).
"""

from __future__ import annotations

import torch
from torch import nn

from aermani.models.layers import ReferenceLayers

POOLS = ("mean", "last")


class TCNEncoder(nn.Module):
    def __init__(
        self,
        frame_dim: int,  # the vehicle's 3 (6+n)
        *,  # embed_dim, channels, pool come from the model's config (conf/model/regime_diffusion.yaml)
        embed_dim: int,
        channels: int,
        kernel_size: int = 3,
        dilations: tuple[int, ...] = (1, 2),
        groups: int = 8,
        pool: str,
    ):
        super().__init__()
        if int(embed_dim) <= 0:
            raise ValueError(f"embed_dim must be > 0, got embed_dim={embed_dim}")
        if int(channels) <= 0 or channels % groups != 0:
            raise ValueError(f"encoder channels must be > 0 and divisible by groups={groups}, got {channels}")
        if pool not in POOLS:
            raise ValueError(f"encoder pool must be one of {POOLS}, got {pool!r}")
        self.pool = pool
        self.kernel_size = int(kernel_size)
        self.dilations = tuple(int(d) for d in dilations)
        convs, norms = [], []
        c_in = frame_dim
        for d in self.dilations:
            convs.append(nn.Conv1d(c_in, channels, kernel_size, dilation=d))
            norms.append(nn.GroupNorm(groups, channels))
            c_in = channels
        self.convs = nn.ModuleList(convs)
        self.norms = nn.ModuleList(norms)
        self.proj = nn.Linear(channels, embed_dim)

    def forward(self, frames: torch.Tensor, layers=ReferenceLayers) -> torch.Tensor:
        """frames (B, L+1, frame_dim) normalized -> r_t (B, embed_dim). layers: the layer set that runs the modules
        (models/layers.py; the loss's comes from accel.layers); same weights, same function."""
        h = layers.enter(frames)
        for conv, norm, d in zip(self.convs, self.norms, self.dilations):
            h = layers.causal_conv_tanh(conv, norm, h, (self.kernel_size - 1) * d)  # causal: left padding only
        h = h.mean(layers.time_axis) if self.pool == "mean" else h.select(layers.time_axis, -1)
        return self.proj(h)
