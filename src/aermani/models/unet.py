"""Conditional temporal 1-D U-Net eps_theta over the horizon S (DroneDiffusion / Diffusion-Policy style).

Input H^k (B, S, h_dim), diffusion step k, condition c (B, cond_in) -> predicted noise (B, S, h_dim).

Every residual block is  Conv-GN-Mish -> FiLM -> Conv-GN-Mish  (+ 1x1 conv skip when widths differ).
FiLM (scale, shift) of block j is a linear map of [mish(t_emb_k), mish(c_emb)], written as two linears
  film = film_t[j](mish(t_emb_k)) + film_c[j](mish(c_emb)),  scale = 1 + film[:C], shift = film[C:]
which is exactly one linear layer on the concatenation. The split is what makes the fast sampler
possible: the k-part is tabulated for all K steps once, the condition part once per control step.

Layout: levels i = 0..n-1 with widths down_dims[i] at length S / 2**i. Down path: `depth` blocks per
level, skip saved, strided conv to halve the length (not after the last level). Then `mid_blocks`
blocks at the bottom. Up path for each level but the last: transposed conv doubles the length,
concat with that level's skip, `depth` blocks. Output: Conv-GN-Mish then a 1x1 conv to h_dim.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from aermani.models.layers import ReferenceLayers


def sinusoidal_embedding(k: torch.Tensor, dim: int, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Fixed sinusoidal features of the (float) diffusion step k (B,) -> (B, dim), in `dtype` (the tests' float64
    reference runs the whole network in float64)."""
    half = dim // 2
    freqs = torch.exp(-math.log(10000.0) * torch.arange(half, dtype=dtype, device=k.device) / max(half - 1, 1))
    arg = k.to(dtype)[:, None] * freqs[None]
    return torch.cat([arg.sin(), arg.cos()], dim=-1)


class ConvGNMish(nn.Module):
    def __init__(self, c_in: int, c_out: int, kernel_size: int, groups: int):
        super().__init__()
        self.conv = nn.Conv1d(c_in, c_out, kernel_size, padding=kernel_size // 2)
        self.norm = nn.GroupNorm(groups, c_out)

    def forward(self, x):
        return F.mish(self.norm(self.conv(x)))


class FiLMResBlock(nn.Module):
    def __init__(self, c_in: int, c_out: int, time_dim: int, cond_dim: int, kernel_size: int, groups: int):
        super().__init__()
        self.c_out = c_out
        self.block1 = ConvGNMish(c_in, c_out, kernel_size, groups)
        self.block2 = ConvGNMish(c_out, c_out, kernel_size, groups)
        self.film_t = nn.Linear(time_dim, 2 * c_out)
        self.film_c = nn.Linear(cond_dim, 2 * c_out, bias=False)
        self.skip = nn.Conv1d(c_in, c_out, 1) if c_in != c_out else nn.Identity()

    def film(self, t_feat, c_feat):
        """(scale, shift), each (B, c_out, 1)."""
        f = (self.film_t(t_feat) + self.film_c(c_feat)).unsqueeze(-1)
        return 1.0 + f[:, : self.c_out], f[:, self.c_out :]

    def forward(self, x, t_feat, c_feat):
        scale, shift = self.film(t_feat, c_feat)
        h = self.block1(x) * scale + shift
        return self.block2(h) + self.skip(x)


class ConditionalUNet1D(nn.Module):
    def __init__(
        self,
        horizon: int,
        h_dim: int,
        cond_in: int,
        *,  # the sizes come from the model's config (conf/model/diffusion.yaml), never from a default here
        down_dims,
        kernel_size: int,
        groups: int,
        cond_dim: int,
        time_dim: int,
        depth: int,
        mid_blocks: int,
    ):
        super().__init__()
        down_dims = [int(d) for d in down_dims]
        if not down_dims or any(d <= 0 or d % groups for d in down_dims):
            raise ValueError(f"down_dims must be non-empty positive multiples of groups={groups}, got {down_dims}")
        factor = 2 ** (len(down_dims) - 1)
        if horizon % factor:
            allowed = [factor * m for m in range(1, 5)]
            raise ValueError(
                f"horizon S={horizon} must be divisible by 2**(len(down_dims)-1)={factor} for down_dims={down_dims}; "
                f"allowed S: multiples of {factor} (e.g. {allowed}) or use fewer levels"
            )
        if kernel_size < 1 or kernel_size % 2 == 0:
            raise ValueError(f"kernel_size must be odd and >= 1, got {kernel_size}")
        if depth < 1 or mid_blocks < 0:
            raise ValueError(f"need depth >= 1 and mid_blocks >= 0, got depth={depth}, mid_blocks={mid_blocks}")
        if cond_dim < 1 or time_dim < 2 or time_dim % 2:
            raise ValueError(f"need cond_dim >= 1 and an even time_dim >= 2, got {cond_dim}, {time_dim}")
        self.horizon, self.h_dim, self.time_dim = horizon, h_dim, time_dim
        self.time_mlp = nn.Sequential(nn.Linear(time_dim, 2 * time_dim), nn.Mish(), nn.Linear(2 * time_dim, time_dim))
        self.cond_mlp = nn.Sequential(nn.Linear(cond_in, cond_dim), nn.Mish(), nn.Linear(cond_dim, cond_dim))

        def block(ci, co):
            return FiLMResBlock(ci, co, time_dim, cond_dim, kernel_size, groups)

        n = len(down_dims)
        self.down = nn.ModuleList()
        self.downsample = nn.ModuleList()
        c = h_dim
        for i, d in enumerate(down_dims):
            self.down.append(nn.ModuleList([block(c if j == 0 else d, d) for j in range(depth)]))
            c = d
            if i < n - 1:
                self.downsample.append(nn.Conv1d(d, d, 3, stride=2, padding=1))
        self.mid = nn.ModuleList([block(c, c) for _ in range(mid_blocks)])
        self.upsample = nn.ModuleList()
        self.up = nn.ModuleList()
        for i in reversed(range(n - 1)):
            d = down_dims[i]
            self.upsample.append(nn.ConvTranspose1d(c, c, 4, stride=2, padding=1))
            self.up.append(nn.ModuleList([block(c + d if j == 0 else d, d) for j in range(depth)]))
            c = d
        self.final = ConvGNMish(c, c, kernel_size, groups)
        self.out = nn.Conv1d(c, h_dim, 1)

    def blocks(self) -> list[FiLMResBlock]:
        """All FiLM blocks in execution order."""
        out = [b for level in self.down for b in level] + list(self.mid)
        return out + [b for level in self.up for b in level]

    def time_features(self, k: torch.Tensor) -> torch.Tensor:
        return F.mish(self.time_mlp(sinusoidal_embedding(k, self.time_dim, self.time_mlp[0].weight.dtype)))

    def cond_features(self, cond: torch.Tensor) -> torch.Tensor:
        return F.mish(self.cond_mlp(cond))

    def forward(self, x: torch.Tensor, k, cond: torch.Tensor, layers=ReferenceLayers) -> torch.Tensor:
        """x (B, S, h_dim), k int or (B,) diffusion step (0-based, diffusers convention), cond (B, cond_in).
        layers: the layer set that runs the modules (models/layers.py; the loss's comes from accel.layers)."""
        B = x.shape[0]
        k = torch.as_tensor(k, device=x.device).reshape(-1).expand(B)
        t_feat, c_feat = layers.features(self, k, cond)
        h = layers.enter(x)
        skips = []
        for i, level in enumerate(self.down):
            for b in level:
                h = layers.block(b, h, t_feat, c_feat)
            if i < len(self.downsample):
                skips.append(h)
                h = layers.down(self.downsample[i], h)
        for b in self.mid:
            h = layers.block(b, h, t_feat, c_feat)
        for up, level in zip(self.upsample, self.up):
            h = torch.cat([layers.up(up, h), skips.pop()], dim=layers.channel_axis)
            for b in level:
                h = layers.block(b, h, t_feat, c_feat)
        return layers.exit(self, h)

