"""The fast real-time reverse process of a trained diffusion residual model (no Lightning, no Hydra).

    sampler = FastDiffusionSampler(model, batch=1, backend="auto", final_step=1)
    H = sampler(frames, generator=g)        # frames (B, L+1, F) normalized -> H (B, S, h_dim) normalized

A sampler is a lowering of the model (how its U-Net is rewritten; lowering.py, dense_core.py, taps_core.py) run by a
backend (how that rewrite is executed; backends/, one module each, registered in backends.BACKENDS): "eager"
(the Python loop), "torchscript", "compile" (torch.compile), "onnx" (ONNX Runtime) or "native" (one C++ loop, the
fastest; needs a C++ compiler). "auto" takes the fastest one available here (backends.AUTO_ORDER). lowering
"dense" or "taps"; None: the backend's own. All are checked against the reference loop.
"""

from __future__ import annotations

import torch

from aermani.accel.sampler.backends import resolve
from aermani.accel.sampler.dense_core import DenseCore
from aermani.accel.sampler.taps_core import TapsCore

LOWERINGS = {"dense": DenseCore, "taps": TapsCore}


def draw_noise(out: torch.Tensor, generator=None) -> torch.Tensor:
    """Fill out (n_draws, B, S, h_dim) with the reference loop's draws (models.diffusion.reference_loop), in its
    order: out[0] = H^K, out[i] the i-th step's (B, S, h_dim) draw."""
    if out[0].numel() % 16 == 0:  # torch fills normals in blocks of 16: one call = the draws in turn
        return torch.randn(out.shape, generator=generator, out=out)
    for i in range(out.shape[0]):
        torch.randn(out.shape[1:], generator=generator, out=out[i])
    return out


class FastDiffusionSampler:
    """sampler(frames, noise=None, generator=None, final_step=None) -> (B, S, h_dim), normalized units.

    frames (B, L+1, F) normalized with B == batch; noise (n_noise, B, S, h_dim) injects H^K and the per-step
    draws (see .n_noise); else they are drawn from `generator` into a preallocated buffer in the reference
    loop's order, so both paths give the same numbers for the same generator state. threads: the backend's
    (onnx: intra-op threads, default 1; native: batch parts run in parallel, default torch's threads)."""

    def __init__(self, model, batch: int = 1, backend: str = "eager", final_step: int = 0,
                 threads: int | None = None, lowering: str | None = None):
        if not getattr(model, "is_diffusion", False):
            raise ValueError(f"the fast sampler runs diffusion models, got {getattr(model, 'name', type(model))!r}")
        if lowering is not None and lowering not in LOWERINGS:
            raise ValueError(f"lowering must be one of {tuple(LOWERINGS)} or None, got {lowering!r}")
        if final_step not in (0, 1):
            raise ValueError(f"final_step must be 0 (H^0) or 1 (H^1), got {final_step}")
        if int(batch) < 1:
            raise ValueError(f"batch must be >= 1, got {batch}")
        backend, runner = resolve(backend, lowering)
        lowering = runner.lowerings[0] if lowering is None else lowering
        self.core = LOWERINGS[lowering](model).eval()
        if final_step >= self.core.n_steps:
            raise ValueError(f"final_step=1 needs at least 2 inference steps, have {self.core.n_steps}")
        self.batch, self.backend, self.final_step, self.lowering = int(batch), backend, final_step, lowering
        self.n_noise, self.n_steps = self.core.n_noise, self.core.n_steps
        self.noise = torch.zeros(self.n_noise, self.batch, self.core.S, self.core.h_dim)
        self._fn = runner.build(self.core, self.batch, final_step, threads)

    def __call__(self, frames, noise=None, generator=None, final_step: int | None = None):
        fs = self.final_step if final_step is None else final_step
        if tuple(frames.shape) != (self.batch, self.core.L1, frames.shape[-1]):
            raise ValueError(f"frames must have shape ({self.batch}, {self.core.L1}, F), got {tuple(frames.shape)}")
        if noise is None:
            noise = draw_noise(self.noise, generator)
        elif tuple(noise.shape) != tuple(self.noise.shape):
            raise ValueError(f"noise must have shape {tuple(self.noise.shape)} (n_noise, B, S, h_dim), "
                             f"got {tuple(noise.shape)}")
        with torch.inference_mode():
            return self._fn(frames, noise, fs)
