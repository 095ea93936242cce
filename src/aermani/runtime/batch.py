"""Batched prediction on whole arrays of physical windows (open-loop scoring, plots).

A diffusion model draws through accel's Sampler with `backend`: "auto" takes the fastest here (native where a C++
compiler builds it), "eager" runs the model's own reference loop (model.sample). Both draw the same noise from the
same generator in the same order, so they give the same draws to float32 rounding. Other models predict and sample
through their own torch code. A control-affine model (model.config.residual=affine) is scored at the logged
commands: ``predict_batch(frames, tau)`` with tau (N, S, D) physical, tau_t..tau_{t+S-1} of each window.
"""

from __future__ import annotations

import numpy as np
import torch

from aermani.accel.sampler import Sampler
from aermani.runtime.artifact import Artifact, load_artifact

# Most chains per reference-loop call (the fast path draws the same noise per chunk and cuts it finer itself,
# accel/sampler/draws.py): larger calls cost more per chain, their activations falling out of cache (timings:
# docs/decisions.md, "Chains per call").
CHAINS_PER_CALL = 8192


class BatchPredictor:
    """Physical frames (N, L+1, 3 D) in, physical H_t (N, D) out (D = 6+n, the vehicle's), in chunks so memory stays
    flat.

    ``steps``: the reverse-process iterates ``sample_steps`` returns: (0, 1) for a diffusion model with at least two
    inference steps (H^0 and the H^1 the closed loop flies by default), else (0,). ``backend``, ``lowering``:
    diffusion only, as above (eval config: predictor.backend, predictor.lowering). ``chains``: most chains per
    chunk of windows (CHAINS_PER_CALL), which fixes the noise layout."""

    def __init__(self, artifact, seed: int = 0, chunk: int = 4096, backend: str = "auto",
                 lowering: str | None = None, chains: int | None = None, inference: str | None = None,
                 inference_steps: int | None = None):
        artifact = artifact if isinstance(artifact, Artifact) else load_artifact(artifact)
        self.artifact = artifact.with_inference(inference, inference_steps)
        self.model = self.artifact.model.eval()
        self.normalizer = self.artifact.normalizer
        self.probabilistic = self.model.probabilistic
        self.seed = seed
        self.chunk = chunk
        diffusion = self.model.is_diffusion
        if not diffusion and (backend not in ("auto", "eager") or lowering is not None):
            raise ValueError(f"backend={backend!r} and lowering={lowering!r} are diffusion-only options; model "
                             f"{self.model.name!r} takes backend='auto' or 'eager', lowering=None")
        self._sampler = Sampler(self.model, backend, lowering) if diffusion else None
        self.backend = self._sampler.backend if diffusion else "eager"
        self.chains = int(CHAINS_PER_CALL if chains is None else chains)
        if self.chains < 1:
            raise ValueError(f"chains must be >= 1 (chains per chunk of windows), got {chains}")
        two = diffusion and len(self.model.scheduler.timesteps) >= 2
        self.steps = (0, 1) if two else (0,)

    @property
    def h_std(self) -> np.ndarray:
        return self.normalizer.h_std.numpy().astype(np.float64)

    def _chunks(self, frames: np.ndarray, n: int = 1):
        size = max(1, min(self.chunk, self.chains // max(1, int(n))))
        for start in range(0, len(frames), size):
            chunk = torch.as_tensor(frames[start:start + size], dtype=torch.float32)
            yield self.normalizer.normalize_frames(chunk)

    def _draws(self, f: torch.Tensor, n: int, g: torch.Generator, steps: tuple) -> dict:
        if self._sampler is not None:
            return self._sampler(f, n, g, steps)
        return {0: self.model.sample(f, n, g)}

    def _denormalized(self, frames: np.ndarray, n: int, steps: tuple) -> dict:
        g = torch.Generator().manual_seed(self.seed)
        out = {k: [] for k in steps}
        for f in self._chunks(frames, n):
            for k, h in self._draws(f, n, g, steps).items():
                out[k].append(self.normalizer.denormalize_h(h[:, :, 0]))
        return {k: torch.cat(v, dim=1).double().numpy() for k, v in out.items()}

    @property
    def affine(self) -> bool:
        return self.model.affine

    @torch.inference_mode()
    def predict_batch(self, frames: np.ndarray, tau: np.ndarray | None = None) -> np.ndarray:
        if self.model.affine:
            return self._predict_affine(frames, tau)
        if tau is not None:
            raise ValueError(f"tau is an affine model's input; model {self.model.name!r} is plain "
                             f"(model.config.residual=plain) and predicts from the frames alone")
        if self.model.is_diffusion:  # model.predict: the mean of predict_samples draws at H^0
            return self._denormalized(frames, int(self.model.config["predict_samples"]), (0,))[0].mean(0)
        g = torch.Generator().manual_seed(self.seed)
        out = [self.normalizer.denormalize_h(self.model.predict(f, g)[:, 0]) for f in self._chunks(frames)]
        return torch.cat(out).double().numpy()

    def _predict_affine(self, frames: np.ndarray, tau: np.ndarray | None) -> np.ndarray:
        if tau is None or np.shape(tau)[:1] != np.shape(frames)[:1]:
            raise ValueError(f"an affine model (model.config.residual=affine) is scored at the logged commands: pass "
                             f"tau (N, S, 6+n) beside the {len(frames)} frames, got "
                             f"{None if tau is None else np.shape(tau)}")
        out, start = [], 0
        for f in self._chunks(frames):
            t = self.normalizer.normalize_commands(torch.as_tensor(tau[start:start + len(f)], dtype=torch.float32))
            out.append(self.normalizer.denormalize_h(self.model.predict(f, tau=t)[:, 0]))
            start += len(f)
        return torch.cat(out).double().numpy()

    @torch.inference_mode()
    def affine_terms(self, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(a (N, D), B (N, D, D)) physical at H_t of an affine model: H_hat_t = a + B tau_t."""
        from aermani.models.affine import physical

        out = [physical(*(x[:, 0] for x in self.model.affine_terms(f)), self.normalizer) for f in self._chunks(frames)]
        return tuple(torch.cat([o[i] for o in out]).double().numpy() for i in (0, 1))

    @torch.inference_mode()
    def sample_batch(self, frames: np.ndarray, n: int) -> np.ndarray:
        """(n, N, D) draws; H^0 for diffusion."""
        return self._denormalized(frames, n, (0,))[0]

    @torch.inference_mode()
    def sample_steps(self, frames: np.ndarray, n: int) -> dict:
        """{step: (n, N, D)} draws of H_t at each of ``self.steps``; for diffusion H^0 and H^1 come from the same
        chains (H^0 is the last denoising step applied to H^1), so step 0 equals ``sample_batch``."""
        return self._denormalized(frames, n, self.steps)
