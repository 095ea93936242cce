"""The diffusion models' settings (models/diffusion.py): the schemas of conf/model/{diffusion,regime_diffusion}.yaml's
``config`` and the only home of their defaults (plain Python: the config schemas read them before torch is
imported)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

from aermani.accel.layers import TRAIN_PATHS

INFERENCE = ("ddpm", "ddim")


@dataclass
class DiffusionConfig:
    """DroneDiffusion's denoiser: a conditional temporal U-Net DDPM on (zeta_t, tau_{t-1})."""

    num_train_timesteps: int = 20  # K
    beta_schedule: str = "squaredcos_cap_v2"
    down_dims: list = field(default_factory=lambda: [32, 64])  # U-Net widths; S must divide by 2**(len-1)
    kernel_size: int = 3
    groups: int = 8
    cond_dim: int = 64
    time_dim: int = 32
    depth: int = 1
    mid_blocks: int = 0
    inference: str = "ddpm"  # one of INFERENCE
    inference_steps: Optional[int] = None  # null = K; fewer with ddim
    predict_samples: int = 1  # point estimate = mean of this many samples
    clip_sample: bool = True  # clamp each step's predicted H^0 (models/diffusion.py says why)
    clip_sample_range: float = 4.0  # [training std]
    # reference | fast | fused: the same loss and gradients; fused = accel/layers/fused (C++ kernels, the fastest on
    # CPU: docs/profile_training.md), which runs the reference layers, with one warning, where no C++ compiler
    # builds them or off CPU; accel=off sets reference (aermani.accel.switch)
    train_path: str = "fused"

    def __post_init__(self):
        K = int(self.num_train_timesteps)
        if K < 1:
            raise ValueError(f"num_train_timesteps K must be >= 1, got {self.num_train_timesteps}")
        if self.inference not in INFERENCE:
            raise ValueError(f"inference must be one of {INFERENCE}, got {self.inference!r}")
        steps = K if self.inference_steps is None else int(self.inference_steps)
        if not 1 <= steps <= K:
            raise ValueError(f"inference_steps must be in [1, K={K}], got {self.inference_steps}")
        if int(self.predict_samples) < 1:
            raise ValueError(f"predict_samples must be >= 1, got {self.predict_samples}")
        if self.train_path not in TRAIN_PATHS:
            raise ValueError(f"train_path must be one of {TRAIN_PATHS}, got {self.train_path!r}")
        self.num_train_timesteps, self.inference_steps = K, steps
        self.down_dims = [int(d) for d in self.down_dims]
        for name in ("kernel_size", "groups", "cond_dim", "time_dim", "depth", "mid_blocks", "predict_samples"):
            setattr(self, name, int(getattr(self, name)))
        self.clip_sample, self.clip_sample_range = bool(self.clip_sample), float(self.clip_sample_range)


@dataclass
class RegimeDiffusionConfig(DiffusionConfig):
    """The method: the same denoiser conditioned on a regime descriptor from a TCN encoder as well."""

    embed_dim: int = 32  # regime descriptor size
    encoder_channels: int = 64
    encoder_pool: str = "mean"

    def __post_init__(self):
        super().__post_init__()
        if int(self.embed_dim) <= 0:
            raise ValueError(f"embed_dim must be > 0, got embed_dim={self.embed_dim}")
        self.embed_dim, self.encoder_channels = int(self.embed_dim), int(self.encoder_channels)
