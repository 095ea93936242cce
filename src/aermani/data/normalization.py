"""Per-feature standardization; statistics come from training windows only and are stored in
every checkpoint (as plain lists, so a checkpoint needs no pickled classes)."""

from __future__ import annotations

import numpy as np
import torch

_MIN_STD = 1e-6


class Normalizer(torch.nn.Module):
    def __init__(self, frame_mean, frame_std, h_mean, h_std):
        super().__init__()
        self.register_buffer("frame_mean", torch.as_tensor(np.asarray(frame_mean), dtype=torch.float32))
        frame_std = torch.as_tensor(np.asarray(frame_std), dtype=torch.float32).clamp_min(_MIN_STD)
        self.register_buffer("frame_std", frame_std)
        self.register_buffer("h_mean", torch.as_tensor(np.asarray(h_mean), dtype=torch.float32))
        self.register_buffer("h_std", torch.as_tensor(np.asarray(h_std), dtype=torch.float32).clamp_min(_MIN_STD))

    @classmethod
    def fit(cls, frames: np.ndarray, H: np.ndarray) -> "Normalizer":
        """frames: (N, frame_dim) per-sample frames; H: (N, h_dim)."""
        return cls(frames.mean(0), frames.std(0), H.mean(0), H.std(0))

    def normalize_frames(self, frames):
        return (frames - self.frame_mean) / self.frame_std

    def normalize_commands(self, tau):
        """Commands tau_j (..., D) normalized by the frames' tau_{j-1} statistics (the same signal one frame later):
        what a control-affine residual is evaluated at."""
        d = self.h_mean.shape[0]
        return (tau - self.frame_mean[2 * d:3 * d]) / self.frame_std[2 * d:3 * d]

    def normalize_h(self, H):
        return (H - self.h_mean) / self.h_std

    def denormalize_h(self, H_n):
        return H_n * self.h_std + self.h_mean

    def to_dict(self) -> dict:
        return {k: getattr(self, k).tolist() for k in ("frame_mean", "frame_std", "h_mean", "h_std")}

    @classmethod
    def from_dict(cls, d: dict) -> "Normalizer":
        return cls(d["frame_mean"], d["frame_std"], d["h_mean"], d["h_std"])
