"""n reverse-process draws per window for batch scoring, H^1 and H^0 from the same chains.

FastDraws runs them through the fast sampler (accel/sampler/fast.py, any backend); models.diffusion.reference_draws
through the model's reference loop (model.sample). Both take the noise from the generator in the reference loop's
order (H^K, then each step that adds noise), so the same frames and generator state give the same draws to float32
rounding.
H^0 is the last denoising step applied to H^1: the fast path runs that step as a one-step sampler started at H^1.
The fast path draws a call's noise up front, as model.sample would for those chains, and runs the sampler on
slices of it, so the cut into sampler calls (CALL_CHAINS, the native loop's best size) changes no number.
"""

from __future__ import annotations

import copy

import torch

from aermani.accel.sampler.backends import resolve
from aermani.accel.sampler.fast import FastDiffusionSampler, draw_noise

# Chains per sampler call: the native loop's cost per chain is flat up to here and grows beyond, its activations
# then falling out of cache (timings: docs/decisions.md, "Chains per call").
CALL_CHAINS = 512
MAX_SAMPLERS = 8  # distinct call sizes kept built (a chunk's last call is smaller)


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
    the fast sampler of `backend` ("auto": the fastest here, see accel.sampler.backends). The chains are ordered as
    model.sample orders them (sample-major) and their noise is drawn for all of them at once as model.sample draws
    it, then run CALL_CHAINS at a time: the draws do not depend on how the sampler's calls are cut."""

    def __init__(self, model, backend: str = "auto", lowering: str | None = None, threads: int | None = None,
                 call_chains: int = CALL_CHAINS):
        self.backend, _ = resolve(backend, lowering)  # a bad name fails here; auto says once which one it took
        if int(call_chains) < 1:
            raise ValueError(f"call_chains must be >= 1, got {call_chains}")
        self.model, self.lowering, self.threads, self.call_chains = model, lowering, threads, int(call_chains)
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
        B, both = frames.shape[0], steps != (0,)
        chains, total = frames.repeat(n, 1, 1), n * frames.shape[0]
        main, last = self._pair(min(total, self.call_chains), both)
        shape = (total, *main.noise.shape[2:])
        noise = draw_noise(torch.empty(main.n_noise, *shape), generator)
        # a last step that adds noise: the reference loop draws it after all the others
        extra = draw_noise(torch.empty(last.n_noise - 1, *shape), generator) if both and last.n_noise > 1 else None
        out = {k: torch.empty(shape) for k in steps}
        for a in range(0, total, self.call_chains):
            b = min(total, a + self.call_chains)
            main, last = self._pair(b - a, both)
            out[steps[-1]][a:b] = h = main(chains[a:b], noise=noise[:, a:b])
            if last is not None:
                z = last.noise
                z[0] = h
                if extra is not None:
                    z[1:] = extra[:, a:b]
                out[0][a:b] = last(chains[a:b], noise=z)
        return {k: v.view(n, B, *shape[1:]) for k, v in out.items()}
