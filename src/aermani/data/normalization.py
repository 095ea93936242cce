"""Per-feature standardization; statistics come from training windows only and are stored in
every checkpoint (as plain lists, so a checkpoint needs no pickled classes)."""

from __future__ import annotations

import itertools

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

    @classmethod
    def fit_blocks(cls, frame_blocks, h_blocks) -> "Normalizer":
        """fit() over data given in row blocks (iterables of (n_i, dim) arrays): one block is fit() itself; several are
        merged by Chan et al.'s pairwise rule for means and sums of squared deviations, so the whole never sits in
        memory at once."""
        return cls(*_mean_std(frame_blocks), *_mean_std(h_blocks))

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


def _mean_std(blocks) -> tuple[np.ndarray, np.ndarray]:
    """(mean, std) over the rows of all blocks (float64, population std, as numpy's mean/std of their stack)."""
    it = iter(blocks)
    first = np.asarray(next(it), dtype=np.float64)
    second = next(it, None)
    if second is None:  # a single block: exactly numpy's statistics
        return first.mean(0), first.std(0)
    n, mean, m2 = 0, 0.0, 0.0
    for b in itertools.chain([first, second], it):
        b = np.asarray(b, dtype=np.float64)
        if len(b) == 0:
            continue
        nb, mb = len(b), b.mean(0)
        delta, tot = mb - mean, n + nb
        m2 = m2 + ((b - mb) ** 2).sum(0) + delta ** 2 * (n * nb / tot)
        mean, n = mean + delta * (nb / tot), tot
    return mean, np.sqrt(m2 / n)
