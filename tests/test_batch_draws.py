"""Batch scoring draws (runtime/batch.py, accel/sampler/draws.py): the fast sampler against the reference loop."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from reference64 import error_ratio, float32_bound, last_step, reverse_process

from aermani.accel.sampler.draws import FastDraws
from aermani.conventions import DATA_SCHEMA
from aermani.data.normalization import Normalizer
from aermani.models.base import WindowSpec, build_model
from aermani.models.diffusion import reference_draws
from aermani.runtime.artifact import save_artifact
from aermani.runtime.batch import BatchPredictor
from aermani.vehicle import arm_vehicle

ARM = arm_vehicle()

SPEC = WindowSpec(history=4, horizon=4, **ARM.window_dims())
# DDIM with fewer inference steps than K: the last step's constants depend on the step count too
MODELS = {"ddpm": ("regime_diffusion", {}), "ddpm_plain": ("diffusion", {}),
          "ddim": ("diffusion", {"inference": "ddim", "inference_steps": 3, "num_train_timesteps": 9})}


def _model(kind):
    name, extra = MODELS[kind]
    torch.manual_seed(0)
    kw = {"down_dims": [16, 32], "num_train_timesteps": 6, **extra}
    return build_model(name, SPEC, **kw).eval()


def _frames(n, seed=0):
    return np.random.default_rng(seed).normal(size=(n, SPEC.history + 1, ARM.frame_dim))


@pytest.fixture
def artifact(tmp_path):
    rng = np.random.default_rng(0)
    norm = Normalizer(rng.normal(size=ARM.frame_dim), rng.uniform(0.5, 2, ARM.frame_dim), rng.normal(size=ARM.h_dim),
                      rng.uniform(0.5, 2, ARM.h_dim))
    return save_artifact(tmp_path / "d", _model("ddpm"), norm, SPEC, {"schema": DATA_SCHEMA, "trained_steps": 1})


def _windows(n, seed):
    return torch.randn(n, SPEC.history + 1, ARM.frame_dim, generator=torch.Generator().manual_seed(seed))


@pytest.mark.parametrize("kind", sorted(MODELS))
@pytest.mark.parametrize("backend", ["auto", "eager"])  # eager here: the sampler's lowered core, op by op
def test_fast_draws_are_the_reference_loops_for_the_same_generator(kind, backend):
    """H^0 and H^1 of the fast path (from the same chains, and H^0 alone), and of the reference loop, each
    against the loop in float64 within the float32 bound of tests/reference64.py; 2 seeds x 16 windows x 3."""
    model = _model(kind)
    fast = FastDraws(model, backend)
    K = len(model.scheduler.timesteps)
    for seed in (4, 5):
        f = _windows(16, seed)
        with torch.inference_mode():
            got = fast(f, 3, torch.Generator().manual_seed(seed), (0, 1))
            want = reference_draws(model, f, 3, torch.Generator().manual_seed(seed), (0, 1))
            alone = fast(f, 3, torch.Generator().manual_seed(seed), (0,))
        for k, also in ((0, alone[0]), (1, got[1])):  # H^0 alone: the full chain in one sampler
            assert got[k].shape == (3, 16, SPEC.horizon, ARM.h_dim)
            ref64 = reverse_process(model, f, 3, seed, final_step=k)
            bound = float32_bound(ref64, want[k], steps=K - k)
            for impl in (got[k], want[k], also):
                assert error_ratio(impl, ref64, bound) <= 1.0, k
        assert not torch.allclose(got[0], got[1])


@pytest.mark.parametrize("kind", sorted(MODELS))
def test_fast_h0_is_the_last_denoising_step_applied_to_h1(kind):
    """One step from the fast path's own H^1: against that step in float64, within one step's float32 bound."""
    model = _model(kind)
    for seed in (1, 2):
        f = _windows(16, seed)
        with torch.inference_mode():
            d = FastDraws(model, "auto")(f, 2, torch.Generator().manual_seed(seed), (0, 1))
        ref64 = last_step(model, f, d[1])
        bound = float32_bound(ref64, last_step(model, f, d[1], torch.float32), steps=1)
        assert error_ratio(d[0], ref64, bound) <= 1.0


@pytest.mark.parametrize("chains", [None, 24])  # the default chunk, and 6 windows per chunk (the last 5)
def test_batch_predictor_fast_and_eager_give_the_same_draws(artifact, chains):
    """Both predictors' physical draws (n = 4) against the reference loop in float64 on the same normalized
    chunks and generator, denormalized in float64, within the float32 bound (the chain's error, plus the floor
    that covers the float32 normalization's roundings)."""
    frames = _frames(23)
    fast = BatchPredictor(artifact, seed=2, backend="auto", chains=chains)
    eager = BatchPredictor(artifact, seed=2, backend="eager", chains=chains)
    assert fast.backend != "eager" and eager.backend == "eager"
    norm, K = eager.normalizer, len(eager.model.scheduler.timesteps)

    def physical64(n, k):
        g = torch.Generator().manual_seed(2)  # H^0 and H^1 draw the same noise: the last step adds none
        h = [reverse_process(eager.model, f, n, g, final_step=k)[:, :, 0] for f in eager._chunks(frames, n)]
        return torch.cat(h, dim=1) * norm.h_std.double() + norm.h_mean.double()

    a, b = fast.sample_steps(frames, 4), eager.sample_steps(frames, 4)
    outs = [(a[k], b[k], physical64(4, k), K - k) for k in (0, 1)]
    outs.append((fast.predict_batch(frames), eager.predict_batch(frames), physical64(1, 0).mean(0), K))  # 1 draw
    for got, want, ref64, steps in outs:
        bound = float32_bound(ref64, torch.from_numpy(want), steps)
        assert error_ratio(torch.from_numpy(got), ref64, bound) <= 1.0
        assert error_ratio(torch.from_numpy(want), ref64, bound) <= 1.0


def test_the_cut_into_sampler_calls_changes_no_draw():
    """Bit for bit: each chain's sums run in the same order whatever the call's size (as for the native loop's
    thread split, tests/test_diffusion.py), so no tolerance is needed on any CPU."""
    model = _model("ddpm")
    f = _windows(9, 0)
    with torch.inference_mode():
        one = FastDraws(model, "auto", call_chains=1000)(f, 3, torch.Generator().manual_seed(0), (0, 1))
        for chains in (1, 5, 7):
            cut = FastDraws(model, "auto", call_chains=chains)(f, 3, torch.Generator().manual_seed(0), (0, 1))
            for k in (0, 1):
                torch.testing.assert_close(cut[k], one[k], atol=0, rtol=0)


def test_batch_predictor_is_deterministic_by_seed(artifact):
    frames = _frames(10)
    a = BatchPredictor(artifact, seed=5).sample_steps(frames, 3)
    b = BatchPredictor(artifact, seed=5).sample_steps(frames, 3)
    c = BatchPredictor(artifact, seed=6).sample_steps(frames, 3)
    for k in (0, 1):
        np.testing.assert_array_equal(a[k], b[k])
        assert not np.allclose(a[k], c[k])


def test_batch_predictor_refuses_bad_options(artifact):
    with pytest.raises(ValueError, match="backend must be 'auto' or one of .*'nope'"):
        BatchPredictor(artifact, backend="nope")
    with pytest.raises(ValueError, match="lowering='taps' needs a fast-sampler backend"):
        BatchPredictor(artifact, backend="eager", lowering="taps")
    with pytest.raises(ValueError, match="chains must be >= 1"):
        BatchPredictor(artifact, chains=-1)
    with pytest.raises(ValueError, match="call_chains must be >= 1, got 0"):
        FastDraws(_model("ddpm"), call_chains=0)
