"""Batched prediction on whole arrays of physical windows (open-loop scoring, plots)."""

from __future__ import annotations

import numpy as np
import torch

from aermani.runtime.artifact import Artifact, load_artifact


class BatchPredictor:
    """Physical frames (N, L+1, 24) in, physical H_t (N, 8) out, in chunks so memory stays flat."""

    def __init__(self, artifact, seed: int = 0, chunk: int = 4096):
        self.artifact = artifact if isinstance(artifact, Artifact) else load_artifact(artifact)
        self.model = self.artifact.model.eval()
        self.normalizer = self.artifact.normalizer
        self.probabilistic = self.model.probabilistic
        self.seed = seed
        self.chunk = chunk

    @property
    def h_std(self) -> np.ndarray:
        return self.normalizer.h_std.numpy().astype(np.float64)

    def _chunks(self, frames: np.ndarray):
        for start in range(0, len(frames), self.chunk):
            yield self.normalizer.normalize_frames(torch.as_tensor(frames[start:start + self.chunk], dtype=torch.float32))

    @torch.inference_mode()
    def predict_batch(self, frames: np.ndarray) -> np.ndarray:
        g = torch.Generator().manual_seed(self.seed)
        out = [self.normalizer.denormalize_h(self.model.predict(f, g)[:, 0]) for f in self._chunks(frames)]
        return torch.cat(out).double().numpy()

    @torch.inference_mode()
    def sample_batch(self, frames: np.ndarray, n: int) -> np.ndarray:
        g = torch.Generator().manual_seed(self.seed)
        out = [self.normalizer.denormalize_h(self.model.sample(f, n, g)[:, :, 0]) for f in self._chunks(frames)]
        return torch.cat(out, dim=1).double().numpy()
