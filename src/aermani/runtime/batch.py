"""Batched prediction on whole arrays of physical windows (open-loop scoring, plots)."""

from __future__ import annotations

import numpy as np
import torch

from aermani.runtime.artifact import Artifact, load_artifact


CHAINS_PER_CALL = 8192


class BatchPredictor:
    """Physical frames (N, L+1, 24) in, physical H_t (N, 8) out, in chunks so memory stays flat.

    ``steps``: the reverse-process iterates ``sample_steps`` returns: (0, 1) for a diffusion model with at least two
    inference steps (H^0 and the H^1 the closed loop flies by default), else (0,)."""

    def __init__(self, artifact, seed: int = 0, chunk: int = 4096):
        self.artifact = artifact if isinstance(artifact, Artifact) else load_artifact(artifact)
        self.model = self.artifact.model.eval()
        self.normalizer = self.artifact.normalizer
        self.probabilistic = self.model.probabilistic
        self.seed = seed
        self.chunk = chunk
        diffusion = self.model.is_diffusion and len(self.model.scheduler.timesteps) >= 2
        self.steps = (0, 1) if diffusion else (0,)

    @property
    def h_std(self) -> np.ndarray:
        return self.normalizer.h_std.numpy().astype(np.float64)

    def _chunks(self, frames: np.ndarray, n: int = 1):
        # At most ~8k chains per call when sampling n per window: measured 0.80 ms per 20-step chain at 8k, 1.19 ms
        # at 64k (the [32, 64] U-Net, one thread), the larger activations falling out of cache.
        size = max(1, min(self.chunk, CHAINS_PER_CALL // max(1, int(n))))
        for start in range(0, len(frames), size):
            chunk = torch.as_tensor(frames[start:start + size], dtype=torch.float32)
            yield self.normalizer.normalize_frames(chunk)

    @torch.inference_mode()
    def predict_batch(self, frames: np.ndarray) -> np.ndarray:
        g = torch.Generator().manual_seed(self.seed)
        out = [self.normalizer.denormalize_h(self.model.predict(f, g)[:, 0]) for f in self._chunks(frames)]
        return torch.cat(out).double().numpy()

    @torch.inference_mode()
    def sample_batch(self, frames: np.ndarray, n: int) -> np.ndarray:
        g = torch.Generator().manual_seed(self.seed)
        out = [self.normalizer.denormalize_h(self.model.sample(f, n, g)[:, :, 0]) for f in self._chunks(frames, n)]
        return torch.cat(out, dim=1).double().numpy()

    @torch.inference_mode()
    def sample_steps(self, frames: np.ndarray, n: int) -> dict:
        """{step: (n, N, 8)} draws of H_t at each of ``self.steps``; for diffusion H^0 and H^1 come from the same
        chains (H^0 is the last denoising step applied to H^1), so step 0 equals ``sample_batch``."""
        if self.steps == (0,):
            return {0: self.sample_batch(frames, n)}
        g = torch.Generator().manual_seed(self.seed)
        out = {0: [], 1: []}
        for f in self._chunks(frames, n):
            h1, h0 = self._last_step(f, n, g)
            out[1].append(self.normalizer.denormalize_h(h1[:, :, 0]))
            out[0].append(self.normalizer.denormalize_h(h0[:, :, 0]))
        return {k: torch.cat(v, dim=1).double().numpy() for k, v in out.items()}

    def _last_step(self, f: torch.Tensor, n: int, g: torch.Generator):
        """(H^1, H^0) of n chains per window, normalized (n, B, S, 8); the generator advances as in one full chain."""
        m = self.model
        h1 = m.sample(f, n, g, final_step=1)
        x = h1.reshape(-1, *h1.shape[2:])
        t = m.scheduler.timesteps[-1]
        eps = m.denoiser(x, t, m.condition(f).repeat(n, 1))
        h0 = m.scheduler.step(eps, t, x, generator=g).prev_sample
        return h1, h0.view_as(h1)
