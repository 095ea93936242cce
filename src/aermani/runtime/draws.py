"""n reverse-process draws per window for batch scoring, H^1 and H^0 from the same chains.

FastDraws runs them through the runtime's fast sampler (runtime/sampler.py, any backend); eager_draws through the
model's reference loop (model.sample). Both take the noise from the generator in the reference loop's order (H^K,
then each step that adds noise), so the same frames and generator state give the same draws to float32 rounding.
H^0 is the last denoising step applied to H^1: the fast path runs that step as a one-step sampler started at H^1.
"""

from __future__ import annotations

import copy

import torch

from aermani.runtime.backends import resolve
from aermani.runtime.sampler import FastDiffusionSampler

MAX_SAMPLERS = 8  # distinct chain counts kept built (one per chunk size; a flight's last chunk is smaller)


def eager_draws(model, frames: torch.Tensor, n: int, generator: torch.Generator, steps: tuple) -> dict:
    """{step: (n, B, S, h_dim)} normalized draws of the reference loop; steps (0,) or (0, 1)."""
    if steps == (0,):
        return {0: model.sample(frames, n, generator)}
    h1 = model.sample(frames, n, generator, final_step=1)
    x = h1.reshape(-1, *h1.shape[2:])
    t = model.scheduler.timesteps[-1]
    eps = model.denoiser(x, t, model.condition(frames).repeat(n, 1))
    h0 = model.scheduler.step(eps, t, x, generator=generator).prev_sample
    return {0: h0.view_as(h1), 1: h1}


def last_step_only(model):
    """A view of `model` (same weights) whose reverse process is only its last step, with that step's constants
    (diffusers' formulas see the same timestep and, for DDIM, the same step count): sampled from noise[0] = x, it
    returns that step applied to x."""
    view = copy.copy(model)
    view.scheduler = copy.deepcopy(model.scheduler)
    view.scheduler.timesteps = model.scheduler.timesteps[-1:].clone()
    return view


class FastDraws:
    """draws(frames (B, L+1, F) normalized, n, generator, steps) -> {step: (n, B, S, h_dim)} normalized, through
    the fast sampler of `backend` ("auto": the fastest here, see runtime.backends). Chains are ordered as
    model.sample orders them (sample-major), one sampler call per call of this."""

    def __init__(self, model, backend: str = "auto", lowering: str | None = None, threads: int | None = None):
        self.backend, _ = resolve(backend, lowering)  # a bad name fails here; auto says once which one it took
        self.model, self.lowering, self.threads = model, lowering, threads
        self._last = last_step_only(model)
        self._samplers: dict[tuple[int, bool], tuple] = {}

    def _build(self, model, chains: int, final_step: int) -> FastDiffusionSampler:
        return FastDiffusionSampler(model, batch=chains, backend=self.backend, final_step=final_step,
                                    threads=self.threads, lowering=self.lowering)

    def _pair(self, chains: int, both: bool) -> tuple:
        key = (chains, both)
        if key not in self._samplers:
            if len(self._samplers) >= MAX_SAMPLERS:
                self._samplers.pop(next(iter(self._samplers)))
            main = self._build(self.model, chains, 1 if both else 0)
            self._samplers[key] = (main, self._build(self._last, chains, 0) if both else None)
        return self._samplers[key]

    def __call__(self, frames: torch.Tensor, n: int, generator: torch.Generator, steps: tuple) -> dict:
        B = frames.shape[0]
        chains = frames.repeat(n, 1, 1)
        main, last = self._pair(n * B, steps != (0,))
        out = {steps[-1]: main(chains, generator=generator)}
        if last is not None:
            noise = last.noise
            noise[0] = out[1]
            for i in range(1, last.n_noise):  # a last step that adds noise draws it as the reference step does
                torch.randn(noise.shape[1:], generator=generator, out=noise[i])
            out[0] = last(chains, noise=noise)
        return {k: v.view(n, B, *v.shape[1:]) for k, v in out.items()}
