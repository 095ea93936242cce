"""Float64 references and float32 error bounds for the tests that compare two implementations of one computation.

Two float32 implementations of one computation (the reverse process as the reference loop and as a fast sampler,
native C++ or a rewritten graph; a layer and its gradients, reference and fused) round differently: other
summation orders, FMA or not, other vector widths on another CPU. Comparing them with each other at a fixed
tolerance passes or fails by chance on some CPU. Instead each is compared with the same computation in float64
(e.g. `reverse_process` with dtype=float64, `predict` for the point models: exact to ~1e-16 against float32's 1e-7)
within `float32_bound`:

    |impl - ref64| <= SPREAD * max |eager32 - ref64| + K * EPS32 * max(1, max |ref64|)

eager32 is the reference implementation in float32. The first term is this input's own float32 error: the K chained
steps amplify a rounding error by the chain's (input-dependent) Jacobian, the same for every implementation, so a
correct one lands within a small multiple of it (SPREAD: the largest error of a batch is one chain's, whose rounding
errors line up more or less by chance; 8 is about twice the worst ratio seen between two implementations). The floor
is one float32 rounding per step of a value of the output's magnitude, for inputs where the reference loop happens
to round almost exactly.
"""

from __future__ import annotations

import contextlib
import copy

import gpytorch
import torch
from diffusers.schedulers import scheduling_ddim, scheduling_ddpm

EPS32 = torch.finfo(torch.float32).eps
SPREAD = 8.0


@contextlib.contextmanager
def _scheduler_noise_from(draw):
    """The diffusers schedulers take their step noise from draw(shape, dtype) instead of a generator."""
    saved = scheduling_ddpm.randn_tensor, scheduling_ddim.randn_tensor

    def take(shape, generator=None, device=None, dtype=None, **_):
        return draw(shape, dtype)

    scheduling_ddpm.randn_tensor = scheduling_ddim.randn_tensor = take
    try:
        yield
    finally:
        scheduling_ddpm.randn_tensor, scheduling_ddim.randn_tensor = saved


@contextlib.contextmanager
def float32_normals():
    """torch.randn_like draws float32 normals and casts them: a float64 run sees the float32 run's draws for the
    same seed (torch fills float64 normals from other bits)."""
    saved = torch.randn_like

    def like(t, **kw):
        return saved(t, **{**kw, "dtype": torch.float32}).to(kw.get("dtype") or t.dtype)

    torch.randn_like = like
    try:
        yield
    finally:
        torch.randn_like = saved


def _as(model, dtype):
    current = next(t.dtype for t in model.state_dict().values() if t.is_floating_point())  # linear: buffers only
    return model if current == dtype else copy.deepcopy(model).to(dtype).eval()


@torch.no_grad()
def reverse_process(model, frames: torch.Tensor, n: int, seed, dtype=torch.float64,
                    final_step: int = 0) -> torch.Tensor:
    """model.sample(frames, n, generator, final_step) computed in `dtype` (on a copy of the model), generator =
    `seed` (a torch.Generator, drawn on) or Generator().manual_seed(seed): the same float32 normal draws in the
    same order (H^K, then each step that adds noise), each cast to `dtype`. (n, B, S, h_dim) in `dtype`; in
    float32 it is model.sample's result bit for bit."""
    m = _as(model, dtype)
    g = seed if isinstance(seed, torch.Generator) else torch.Generator().manual_seed(seed)

    def draw(shape, dtype):
        return torch.randn(tuple(shape), generator=g).to(dtype)

    cond = m.condition(frames.to(dtype)).repeat(n, 1)
    x = draw((cond.shape[0], m.spec.horizon, m.spec.h_dim), dtype)
    steps = m.scheduler.timesteps
    with _scheduler_noise_from(draw):
        for t in steps[: len(steps) - final_step]:
            x = m.scheduler.step(m.denoiser(x, t, cond), t, x).prev_sample
    return x.view(n, frames.shape[0], *x.shape[1:])


@torch.no_grad()
def last_step(model, frames: torch.Tensor, x: torch.Tensor, dtype=torch.float64) -> torch.Tensor:
    """The reverse process's last (noise-free) step applied to x (n, B, S, h_dim) = H^1, in `dtype`."""
    m = _as(model, dtype)
    n, B = x.shape[:2]
    t = m.scheduler.timesteps[-1]
    xs, cond = x.to(dtype).reshape(n * B, *x.shape[2:]), m.condition(frames.to(dtype)).repeat(n, 1)
    with _scheduler_noise_from(lambda shape, dtype: torch.zeros(tuple(shape), dtype=dtype)):
        return m.scheduler.step(m.denoiser(xs, t, cond), t, xs).prev_sample.view_as(x)


@torch.no_grad()
def predict(model, frames: torch.Tensor, dtype=torch.float64) -> torch.Tensor:
    """model.predict(frames) in `dtype` on a copy of the model: the same computation, the GP's Cholesky jitter
    included (gpytorch adds a smaller one in float64 by default; here the float32 one)."""
    m = _as(model, dtype)
    jitter = gpytorch.settings.variational_cholesky_jitter.value(torch.float32)
    with gpytorch.settings.variational_cholesky_jitter(float_value=jitter, double_value=jitter):
        return m.predict(frames.to(dtype))


def float32_bound(ref64: torch.Tensor, eager32: torch.Tensor, steps: int, scale: float | None = None) -> float:
    """The largest |impl - ref64| a float32 implementation of this computation may have (module docstring):
    `steps` chained roundings of values of size `scale` (default max(1, max |ref64|)) as the floor."""
    own = float((eager32.detach().double() - ref64).abs().max())
    scale = max(1.0, float(ref64.abs().max())) if scale is None else scale
    return SPREAD * own + steps * EPS32 * scale


def error_ratio(got: torch.Tensor, ref64: torch.Tensor, bound: float) -> float:
    """max |got - ref64| / bound: <= 1 passes."""
    return float((got.detach().double() - ref64).abs().max()) / bound


def assert_within_float32_bound(impls: dict, model, frames: torch.Tensor, n: int, seed, final_step: int = 0,
                                transform=None) -> dict:
    """Each of impls {name: tensor shaped like model.sample(frames, n, ...)} within float32_bound of the reference
    loop in float64 for this generator (`seed` as in reverse_process; a Generator is cloned, not drawn on), the
    reference loop's own float32 error measured on the same draws. transform: applied to both references first
    (a denormalization, say). Returns {name: error ratio}."""
    def gen():
        if isinstance(seed, torch.Generator):
            return torch.Generator().set_state(seed.get_state())
        return seed

    ref64 = reverse_process(model, frames, n, gen(), final_step=final_step)
    eager32 = reverse_process(model, frames, n, gen(), torch.float32, final_step)
    if transform is not None:
        ref64, eager32 = transform(ref64), transform(eager32)
    bound = float32_bound(ref64, eager32, steps=len(model.scheduler.timesteps) - final_step)
    ratios = {name: error_ratio(got.reshape(ref64.shape), ref64, bound) for name, got in impls.items()}
    assert max(ratios.values()) <= 1.0, f"error / float32 bound {bound:.3g}: {ratios}"
    return ratios
