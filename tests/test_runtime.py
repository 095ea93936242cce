"""Artifact round trips and the online predictor (runtime/), for every model of the zoo."""

from __future__ import annotations

import ctypes
import logging
import shutil

import numpy as np
import pytest
import torch

from aermani.conventions import DATA_SCHEMA
from aermani.data.normalization import Normalizer
from aermani.models.base import MODEL_REGISTRY, WindowSpec, build_model
from aermani.runtime.artifact import load_artifact, save_artifact
from aermani.accel.sampler import backends
from aermani.runtime.online import OnlinePredictor
from aermani.accel.sampler.fast import LOWERINGS, FastDiffusionSampler
from aermani.vehicle import arm_vehicle

from reference64 import assert_within_float32_bound

ARM = arm_vehicle()

SPEC = WindowSpec(**ARM.window_dims())
SMALL = {"mlp": {"hidden": [16, 16]}, "gp": {"num_inducing": 8}, "gpt2": {"n_layer": 1, "n_embd": 16, "n_head": 2},
         "regime_diffusion": {"down_dims": [16, 32]}, "diffusion": {"down_dims": [16, 32]}}


def _artifact(tmp_path, name):
    torch.manual_seed(0)
    model = build_model(name, SPEC, **SMALL.get(name, {}))
    frames = torch.randn(64, SPEC.history + 1, ARM.frame_dim)
    H = torch.randn(64, SPEC.horizon, ARM.h_dim)
    model.prepare(frames, H, num_train=64)
    if model.trainable:  # one objective evaluation, as training does (initializes lazy state, e.g. the GP's)
        model.loss(frames, H)
    rng = np.random.default_rng(0)
    norm = Normalizer(rng.normal(size=ARM.frame_dim), rng.uniform(0.5, 2, ARM.frame_dim), rng.normal(size=ARM.h_dim),
                      rng.uniform(0.5, 2, ARM.h_dim))
    path = save_artifact(tmp_path / name, model.eval(), norm, SPEC, {"schema": DATA_SCHEMA, "trained_steps": 1})
    return model, norm, path


@pytest.mark.parametrize("name", sorted(MODEL_REGISTRY))
def test_artifact_round_trip_gives_identical_predictions(tmp_path, name):
    model, norm, path = _artifact(tmp_path, name)
    art = load_artifact(path)
    assert art.model_name == name and art.spec == SPEC and art.meta["schema"] == DATA_SCHEMA
    frames = torch.randn(5, SPEC.history + 1, ARM.frame_dim, generator=torch.Generator().manual_seed(2))
    with torch.no_grad():
        a = model.predict(frames, torch.Generator().manual_seed(3))
        b = art.model.predict(frames, torch.Generator().manual_seed(3))
    assert torch.equal(a, b)
    assert torch.equal(art.normalizer.h_std, norm.h_std)
    assert art.model.is_diffusion == hasattr(art.model, "scheduler")  # the capability the runtime dispatches on


@pytest.mark.parametrize("name", ["mlp", "gpt2", "gp", "regime_diffusion"])
def test_online_predictor_zero_until_buffer_full_then_matches_batch(tmp_path, name):
    _, _, path = _artifact(tmp_path, name)
    diffusion = name == "regime_diffusion"
    pred = OnlinePredictor(path, seed=1, output_step=0) if diffusion else OnlinePredictor(path, seed=1)
    rng = np.random.default_rng(0)
    frames = rng.normal(size=(SPEC.history + 1, ARM.frame_dim))
    for f in frames:
        assert not pred.ready and np.all(pred.estimate() == 0)
        pred.push(f[:8], f[8:16], f[16:])
    assert pred.ready
    h = pred.estimate()
    assert h.shape == (ARM.h_dim,) and np.all(np.isfinite(h)) and np.any(h != 0)
    if not diffusion:  # a point estimate: the first step of the batch path's horizon on the same window
        art = load_artifact(path)
        x = art.normalizer.normalize_frames(torch.as_tensor(frames, dtype=torch.float32))[None]
        with torch.no_grad():
            ref = art.normalizer.denormalize_h(art.model.predict(x)[0, 0]).numpy()
        assert np.allclose(h, ref, atol=1e-5)
    pred.reset()
    assert not pred.ready


def test_online_predictor_refuses_bad_width_and_diffusion_only_options(tmp_path):
    _, _, path = _artifact(tmp_path, "mlp")
    pred = OnlinePredictor(path)
    with pytest.raises(ValueError, match="expected 24"):
        pred.push(np.zeros(8), np.zeros(8), np.zeros(7))
    with pytest.raises(ValueError, match="diffusion-only"):
        OnlinePredictor(path, output_step=1)
    with pytest.raises(ValueError, match="diffusion-only"):
        OnlinePredictor(path, lowering="taps")
    with pytest.raises(ValueError, match="diffusion-only"):
        OnlinePredictor(path, backend="native")
    assert OnlinePredictor(path, backend="auto")._sampler is None  # the default backend: every model takes it


def test_another_sampler_for_the_same_weights(tmp_path):
    """predictor.inference / inference_steps: DDIM with 5 steps from a K = 20 checkpoint, the same weights; the
    batch and online predictors take it; a model without a reverse process and a step count beyond K refuse."""
    from aermani.errors import UserError
    from aermani.runtime.batch import BatchPredictor

    _, _, path = _artifact(tmp_path, "regime_diffusion")
    art = load_artifact(path)
    ddim = art.with_inference("ddim", 5)
    assert type(ddim.model.scheduler).__name__ == "DDIMScheduler" and len(ddim.model.scheduler.timesteps) == 5
    assert art.with_inference() is art and len(art.model.scheduler.timesteps) == 20
    for (k, a), b in zip(art.model.state_dict().items(), ddim.model.state_dict().values()):
        assert torch.equal(a, b), k
    frames = np.random.default_rng(0).normal(size=(4, SPEC.history + 1, ARM.frame_dim))
    draws = {name: BatchPredictor(path, seed=3, backend="eager", **kw).sample_batch(frames, 2)
             for name, kw in (("ddpm", {}), ("ddim", dict(inference="ddim", inference_steps=5)))}
    assert draws["ddim"].shape == draws["ddpm"].shape and not np.allclose(draws["ddim"], draws["ddpm"])
    assert OnlinePredictor(path, inference="ddim", inference_steps=5).artifact.model.config["inference"] == "ddim"
    with pytest.raises(UserError, match="inference_steps must be in"):
        art.with_inference("ddim", 50)
    with pytest.raises(UserError, match="diffusion-only"):
        load_artifact(_artifact(tmp_path, "mlp")[2]).with_inference("ddim")


def test_online_predictor_lowerings_agree(tmp_path):
    """The same seed through the dense lowering, the tap lowering and the C++ loop gives the same H_hat (the noise
    order is shared): each within the float32 bound of the reference loop in float64 on the same window and
    generator state (tests/reference64.py), denormalized in float64."""
    _, _, path = _artifact(tmp_path, "regime_diffusion")
    paths = [dict(backend="eager", lowering="dense"), dict(backend="eager", lowering="taps")]
    if shutil.which("c++") or shutil.which("g++"):
        paths.append(dict(backend="native"))
    preds = [OnlinePredictor(path, seed=4, **kw) for kw in paths]
    model, norm = preds[0].model, preds[0].normalizer
    frames = np.random.default_rng(1).normal(size=(SPEC.history + 3, ARM.frame_dim))
    for f in frames:
        for p in preds:
            p.push(f[:8], f[8:16], f[16:])
        state = preds[0].generator.get_state()  # every predictor's: the same seed, the same draws so far
        window = norm.normalize_frames(torch.from_numpy(preds[0]._buffer)).unsqueeze(0)
        estimates = {str(kw): torch.from_numpy(p.estimate()) for kw, p in zip(paths, preds)}
        if preds[0].ready:
            assert_within_float32_bound(estimates, model, window, 1, torch.Generator().set_state(state), 1,
                                        transform=lambda h: norm.denormalize_h(h[0, 0, 0]))
    assert all(np.any(e.numpy() != 0) for e in estimates.values())


def test_load_artifact_errors_name_the_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        load_artifact(tmp_path / "missing.pt")
    bad = tmp_path / "corrupt.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="corrupt.pt"):
        load_artifact(bad)
    _, _, path = _artifact(tmp_path, "mlp")
    art = load_artifact(path)
    with pytest.raises(ValueError, match="history=10 does not match the data's history=5"):
        art.check_compatible(WindowSpec(history=5, **ARM.window_dims()), DATA_SCHEMA)
    with pytest.raises(ValueError, match="schema"):
        art.check_compatible(SPEC, "other-schema/9")


def test_native_backend_without_compiler_says_so(tmp_path, monkeypatch):
    """No C++ compiler: one clear error before any work, naming what was looked for."""
    import aermani.accel.sampler.backends.native as native

    monkeypatch.setattr(native, "_LIB", None)
    monkeypatch.setenv("CXX", str(tmp_path / "no-such-compiler"))
    _, _, path = _artifact(tmp_path, "regime_diffusion")
    with pytest.raises(RuntimeError, match=r"needs a C\+\+ compiler.*no-such-compiler"):
        OnlinePredictor(path, backend="native")


NATIVE = pytest.mark.skipif(not (shutil.which("c++") or shutil.which("g++")), reason="no C++ compiler")


def test_every_registered_backend_is_one_backend_class():
    for name in backends.BACKENDS:
        cls = backends.backend_class(name)
        assert issubclass(cls, backends.Backend) and cls.lowerings and set(cls.lowerings) <= set(LOWERINGS), name
    assert set(backends.AUTO_ORDER) <= set(backends.BACKENDS)
    with pytest.raises(ValueError, match="backend must be 'auto' or one of .*got 'tensorrt'"):
        backends.resolve("tensorrt")


def test_a_new_backend_is_one_registry_line(tmp_path, monkeypatch):
    """The seam: a registry entry naming a Backend subclass is all the sampler needs."""
    model, _, _ = _artifact(tmp_path, "regime_diffusion")
    monkeypatch.setitem(backends.BACKENDS, "eager_copy", "aermani.accel.sampler.backends.eager:EagerBackend")
    frames = torch.randn(2, SPEC.history + 1, ARM.frame_dim, generator=torch.Generator().manual_seed(0))
    a = FastDiffusionSampler(model, batch=2, backend="eager_copy", lowering="taps")
    b = FastDiffusionSampler(model, batch=2, backend="eager", lowering="taps")
    noise = torch.randn(a.n_noise, 2, SPEC.horizon, ARM.h_dim, generator=torch.Generator().manual_seed(1))
    assert a.backend == "eager_copy" and torch.equal(a(frames, noise=noise), b(frames, noise=noise))


@pytest.fixture
def fresh_auto():
    """backend='auto' decides once per process: each test here decides afresh, and leaves no answer behind."""
    backends.auto.cache_clear()
    yield
    backends.auto.cache_clear()


@NATIVE
def test_auto_backend_is_native_where_it_builds_and_says_so(tmp_path, fresh_auto, caplog):
    model, _, _ = _artifact(tmp_path, "regime_diffusion")
    with caplog.at_level(logging.INFO, logger="aermani.accel.sampler.backends"):
        s = FastDiffusionSampler(model, batch=1, backend="auto")
    assert (s.backend, s.lowering) == ("native", "taps")
    assert [r.getMessage() for r in caplog.records] == ["predictor backend: native (auto)"]
    assert FastDiffusionSampler(model, backend="auto", lowering="dense").backend == "torchscript"  # native: taps only


def test_auto_backend_without_compiler_takes_the_next_best(tmp_path, monkeypatch, fresh_auto, caplog):
    """No C++ compiler: auto falls back to torchscript, and the one log line says why native was skipped."""
    from aermani.accel.sampler.backends import native

    monkeypatch.setattr(native, "_LIB", None)
    monkeypatch.setenv("CXX", str(tmp_path / "no-such-compiler"))
    model, _, _ = _artifact(tmp_path, "regime_diffusion")
    with caplog.at_level(logging.INFO, logger="aermani.accel.sampler.backends"):
        s = FastDiffusionSampler(model, batch=1, backend="auto")
    assert (s.backend, s.lowering) == ("torchscript", "dense")
    (line,) = [r.getMessage() for r in caplog.records]
    assert line.startswith("predictor backend: torchscript (auto; native unavailable: ") and "compiler" in line


@NATIVE
def test_native_plan_of_another_version_or_length_is_refused(tmp_path):
    """The integer stream's layout is written in Python and read in C++: both refuse a stream that is not theirs."""
    from aermani.accel.sampler.backends import native
    from aermani.accel.sampler.taps_core import TapsCore

    model, _, _ = _artifact(tmp_path, "regime_diffusion")
    ints, keep = native.plan_ints(TapsCore(model).eval(), 1)
    ptrs = (ctypes.c_void_p * len(keep))(*[t.data_ptr() for t in keep])
    lib = native.library()
    assert lib.aermani_plan_version() == native.PLAN_VERSION == ints[0] and ints[1] == len(ints)
    lib.aermani_plan_destroy(native.create_plan(lib, ints, ptrs, 4.0, 1e-5))  # the stream as written is taken

    n_keep = len(keep)

    def c_side(stream, n_ptrs=n_keep):  # straight to C++, past the Python check
        err = ctypes.create_string_buffer(256)
        plan = lib.aermani_plan_create((ctypes.c_int64 * len(stream))(*stream), len(stream), ptrs, n_ptrs, 4.0, 1e-5,
                                       err, len(err))
        assert not plan, "C++ took a stream it should refuse"
        return err.value.decode()

    old = [native.PLAN_VERSION - 1, *ints[1:]]
    assert "must start [version" in c_side(old)
    with pytest.raises(ValueError, match=r"native plan must start \[version"):
        native.create_plan(lib, old, ptrs, 4.0, 1e-5)
    longer = [*ints, 0]
    assert "must start [version" in c_side(longer)  # its length field says one int less
    with pytest.raises(ValueError, match="its length"):
        native.check_plan(longer)
    assert "the layout read" in c_side([ints[0], len(ints) + 1, *ints[2:], 0])  # header right, one int unread
    cut = ints[: len(ints) // 2]
    assert "plan stream ends at" in c_side([cut[0], len(cut), *cut[2:]])  # header right, the layout runs past it
    assert "weight pointers" in c_side(ints, n_ptrs=len(keep) - 1)
