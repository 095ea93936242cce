"""Batch scoring draws (runtime/batch.py, runtime/draws.py): the fast sampler against the reference loop."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from aermani.conventions import DATA_SCHEMA
from aermani.data.normalization import Normalizer
from aermani.models.base import WindowSpec, build_model
from aermani.runtime.artifact import save_artifact
from aermani.runtime.batch import BatchPredictor
from aermani.runtime.draws import FastDraws, eager_draws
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
    return save_artifact(tmp_path / "d.pt", _model("ddpm"), norm, SPEC, {"schema": DATA_SCHEMA, "trained_steps": 1})


@pytest.mark.parametrize("kind", sorted(MODELS))
@pytest.mark.parametrize("backend", ["auto", "eager"])  # eager here: the sampler's lowered core, op by op
def test_fast_draws_are_the_reference_loops_for_the_same_generator(kind, backend):
    model = _model(kind)
    f = torch.randn(5, SPEC.history + 1, ARM.frame_dim)
    fast = FastDraws(model, backend)
    with torch.inference_mode():
        got = fast(f, 3, torch.Generator().manual_seed(4), (0, 1))
        want = eager_draws(model, f, 3, torch.Generator().manual_seed(4), (0, 1))
        alone = fast(f, 3, torch.Generator().manual_seed(4), (0,))
    for k in (0, 1):
        assert got[k].shape == (3, 5, SPEC.horizon, ARM.h_dim)
        torch.testing.assert_close(got[k], want[k], atol=2e-5, rtol=1e-4)
    torch.testing.assert_close(alone[0], got[0], atol=2e-5, rtol=1e-4)  # H^0 from H^1 = the full chain
    assert not torch.allclose(got[0], got[1])


@pytest.mark.parametrize("kind", sorted(MODELS))
def test_fast_h0_is_the_last_denoising_step_applied_to_h1(kind):
    model = _model(kind)
    f = torch.randn(4, SPEC.history + 1, ARM.frame_dim)
    with torch.inference_mode():
        d = FastDraws(model, "auto")(f, 2, torch.Generator().manual_seed(1), (0, 1))
        x = d[1].reshape(-1, SPEC.horizon, ARM.h_dim)
        t = model.scheduler.timesteps[-1]
        eps = model.denoiser(x, t, model.condition(f).repeat(2, 1))
        h0 = model.scheduler.step(eps, t, x).prev_sample
    torch.testing.assert_close(d[0], h0.view_as(d[0]), atol=2e-5, rtol=1e-4)


@pytest.mark.parametrize("chains", [None, 24])  # the default chunk, and 6 windows per chunk (the last 5)
def test_batch_predictor_fast_and_eager_give_the_same_draws(artifact, chains):
    frames = _frames(23)
    fast = BatchPredictor(artifact, seed=2, backend="auto", chains=chains)
    eager = BatchPredictor(artifact, seed=2, backend="eager", chains=chains)
    assert fast.backend != "eager" and eager.backend == "eager"
    a, b = fast.sample_steps(frames, 4), eager.sample_steps(frames, 4)
    for k in (0, 1):
        np.testing.assert_allclose(a[k], b[k], atol=1e-4, rtol=1e-4)
    np.testing.assert_allclose(fast.predict_batch(frames), eager.predict_batch(frames), atol=1e-4, rtol=1e-4)


def test_the_cut_into_sampler_calls_changes_no_draw():
    model = _model("ddpm")
    f = torch.randn(9, SPEC.history + 1, ARM.frame_dim)
    with torch.inference_mode():
        one = FastDraws(model, "auto", call_chains=1000)(f, 3, torch.Generator().manual_seed(0), (0, 1))
        cut = FastDraws(model, "auto", call_chains=5)(f, 3, torch.Generator().manual_seed(0), (0, 1))
    for k in (0, 1):
        torch.testing.assert_close(cut[k], one[k], atol=1e-6, rtol=1e-6)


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
