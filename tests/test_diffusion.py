"""Diffusion models, fast sampler and their TorchScript and ONNX export (the point models': test_export.py)."""

import json
import shutil
import subprocess
import sys

import pytest
import torch

from aermani.data.normalization import Normalizer
from aermani.models.base import WindowSpec, build_model
from aermani.models.diffusion import reference_loop
from aermani.runtime.artifact import Artifact
from aermani.runtime.export import export_artifact, main as export_main
from aermani.accel.sampler.fast import FastDiffusionSampler
from aermani.vehicle import arm_vehicle

from reference64 import assert_within_float32_bound

ARM = arm_vehicle()

SPEC = WindowSpec(history=10, horizon=8, **ARM.window_dims())
SMALL = dict(down_dims=[16, 32], cond_dim=32, time_dim=16)


def regime_batch(n, gen):
    """Hidden regime m = +-1 shows only in the history (tau of past frames); the last frame is
    regime-free, so (zeta_t, tau_{t-1}) alone cannot tell the residual's sign."""
    m = torch.randint(0, 2, (n, 1, 1), generator=gen).float() * 2 - 1
    frames = torch.randn(n, SPEC.history + 1, SPEC.frame_dim, generator=gen)
    frames[:, :-1, 16:] += 1.5 * m
    H = m + 0.3 * frames[:, -1:, :8].expand(n, SPEC.horizon, 8)
    return frames, H


def train(name, steps, seed=0, batch=64, lr=3e-3, **kw):
    torch.manual_seed(seed)
    model = build_model(name, SPEC, **{**SMALL, **kw})
    opt = torch.optim.Adam(model.parameters(), lr)
    gen = torch.Generator().manual_seed(seed)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # tiny tensors: one thread is faster and immune to a busy machine
    try:
        for _ in range(steps):
            f, H = regime_batch(batch, gen)
            loss = model.loss(f, H)["loss"]
            opt.zero_grad()
            loss.backward()
            opt.step()
    finally:
        torch.set_num_threads(threads)
    return model.eval()


@pytest.fixture(scope="module")
def trained():
    return {"regime_diffusion": train("regime_diffusion", 60), "diffusion": train("diffusion", 30)}


@pytest.mark.parametrize("name", ["regime_diffusion", "diffusion"])
def test_shapes_and_config_roundtrip(name):
    torch.manual_seed(0)
    m = build_model(name, SPEC, **SMALL).eval()
    f = torch.randn(3, 11, 24)
    g = torch.Generator().manual_seed(0)
    assert m.sample(f, 4, g).shape == (4, 3, 8, 8)
    assert m.predict(f).shape == (3, 8, 8)
    assert m.probabilistic and m.use_ema
    json.dumps(m.config)
    m2 = build_model(name, SPEC, **m.config)
    m2.load_state_dict(m.state_dict())
    assert m2.config == m.config
    with pytest.raises(ValueError, match="frames must have shape"):
        m.predict(torch.randn(3, 5, 24))


def test_bad_arguments():
    with pytest.raises(ValueError, match="K must be >= 1"):
        build_model("regime_diffusion", SPEC, num_train_timesteps=0)
    with pytest.raises(ValueError, match="embed_dim"):
        build_model("regime_diffusion", SPEC, embed_dim=0)
    with pytest.raises(ValueError, match=r"S=6 .*allowed S"):
        build_model("diffusion", WindowSpec(horizon=6, **ARM.window_dims()), down_dims=[16, 32, 64])
    with pytest.raises(ValueError, match="inference_steps"):
        build_model("diffusion", SPEC, inference_steps=21)
    with pytest.raises(ValueError, match="inference must be"):
        build_model("diffusion", SPEC, inference="euler")


def test_loss_reaches_encoder():
    torch.manual_seed(0)
    m = build_model("regime_diffusion", SPEC, **SMALL)
    f, H = regime_batch(16, torch.Generator().manual_seed(0))
    m.loss(f, H)["loss"].backward()
    enc = [p.grad for p in m.encoder.parameters()]
    assert all(g is not None for g in enc) and sum(g.abs().sum() for g in enc) > 0
    assert m.denoiser.out.weight.grad.abs().sum() > 0


def _reference(model, frames, seed, final_step=0):
    g = torch.Generator().manual_seed(seed)
    return reference_loop(model.denoiser, model.scheduler, model.condition(frames), model.spec, g, final_step)


NATIVE = pytest.mark.skipif(not (shutil.which("c++") or shutil.which("g++")),
                            reason="backend native needs a C++ compiler")
# the fast paths checked against the reference: both lowerings in eager, and the C++ loop (with 2 threads a
# batch of 5 runs as parts of 3 and 2, so the batch split is exercised too)
PATHS = [dict(lowering="dense"), dict(lowering="taps"), pytest.param(dict(backend="native"), marks=NATIVE, id="native")]


def _noise_like_reference(sampler, seed):
    """Explicit noise tensor holding exactly the draws the reference loop makes from `seed`."""
    g = torch.Generator().manual_seed(seed)
    return torch.stack([torch.randn(sampler.noise.shape[1:], generator=g) for _ in range(sampler.n_noise)])


@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("kw", [{}, dict(inference="ddim", inference_steps=5), dict(clip_sample=False),
                                dict(inference="ddim", inference_steps=4, clip_sample=False)])
def test_fast_sampler_matches_reference(trained, kw, path):
    m = trained["regime_diffusion"]
    if kw:  # same weights, other sampler settings
        m2 = build_model("regime_diffusion", SPEC, **{**m.config, **kw}).eval()
        m2.load_state_dict(m.state_dict())
        m = m2
    fs = FastDiffusionSampler(m, batch=5, **path)
    assert fs.n_noise == (1 if kw.get("inference") == "ddim" else 20)
    for seed in (7, 8):  # unclipped DDPM at K=20 amplifies eps errors of a barely trained net: so does the bound
        f, _ = regime_batch(5, torch.Generator().manual_seed(seed - 4))
        out = fs(f, noise=_noise_like_reference(fs, seed))
        out_g = fs(f, generator=torch.Generator().manual_seed(seed))  # generator path: same draw order
        assert out.abs().max() > 0.5  # not all zeros
        assert_within_float32_bound({"noise": out, "generator": out_g}, m, f, 1, seed)


@pytest.mark.parametrize("path", PATHS)
def test_state_model_fast_sampler(trained, path):
    m = trained["diffusion"]
    fs = FastDiffusionSampler(m, batch=2, **path)
    for seed in (1, 2):
        f, _ = regime_batch(2, torch.Generator().manual_seed(seed + 2))
        assert_within_float32_bound({"fast": fs(f, generator=torch.Generator().manual_seed(seed))}, m, f, 1, seed)


@pytest.mark.parametrize("path", PATHS)
def test_fast_sampler_deeper_unet(path):
    """Three levels, two blocks per level, a middle block, kernel 5: every resample and skip path. Unclipped, so
    no output sits at the clip bound where eps errors would not show."""
    torch.manual_seed(0)
    m = build_model("regime_diffusion", SPEC, down_dims=[8, 16, 32], depth=2, mid_blocks=1, kernel_size=5,
                    cond_dim=16, time_dim=8, num_train_timesteps=6, clip_sample=False, encoder_channels=24,
                    encoder_pool="last").eval()
    f, _ = regime_batch(2, torch.Generator().manual_seed(6))
    fs = FastDiffusionSampler(m, batch=2, **path)
    out = fs(f, noise=_noise_like_reference(fs, 4))
    assert out.std() > 0.5
    assert_within_float32_bound({"fast": out}, m, f, 1, 4)


@NATIVE
def test_native_batch_split_and_strided_noise(trained):
    """Splitting the batch across threads changes nothing (samples are independent), and a strided noise tensor
    is read by value, not by its memory layout."""
    from aermani.accel.sampler.backends.native import NativeCore

    m = trained["regime_diffusion"]
    f, _ = regime_batch(3, torch.Generator().manual_seed(8))
    one, three = NativeCore(m, 3, threads=1), NativeCore(m, 3, threads=3)
    assert len(three.bounds) == 4  # one sample per part
    noise = torch.randn(one.n_noise, 3, 8, 8, generator=torch.Generator().manual_seed(0))
    with torch.inference_mode():
        a, b = one(f, noise), three(f, noise)
        strided = noise.transpose(2, 3).contiguous().transpose(2, 3)  # same values, other strides
        c = one(f, strided)
    torch.testing.assert_close(a, b, atol=0, rtol=0)
    torch.testing.assert_close(a, c, atol=0, rtol=0)


@NATIVE
def test_native_rejects_wrong_shapes_before_running(trained):
    """The C++ loop reads raw pointers: a wrong shape must be a clear error, never an out-of-bounds read."""
    from aermani.accel.sampler.backends.native import NativeCore

    nc = NativeCore(trained["regime_diffusion"], 2)
    f, _ = regime_batch(2, torch.Generator().manual_seed(8))
    noise = torch.randn(nc.n_noise, 2, 8, 8, generator=torch.Generator().manual_seed(0))
    with pytest.raises(ValueError, match=r"frames must have shape \(2, 11, 24\).*got \(2, 11, 23\)"):
        nc(f[..., :23], noise)
    with pytest.raises(ValueError, match=r"noise must have shape .*got \(1, 2, 8, 8\)"):
        nc(f, noise[:1])
    with pytest.raises(ValueError, match="final_step must be in"):
        nc(f, noise, nc.n_steps)


@NATIVE
def test_native_library_leaves_denormals_alone():
    """Built with -ffast-math, loading the library set flush-to-zero for the whole thread, silently changing
    every later torch result that passes through a denormal."""
    from aermani.accel.sampler.backends import native as native_core

    tiny = torch.tensor([1e-39])  # a float32 denormal
    native_core.library()
    assert float(tiny * 1.0) > 0.0


def test_final_step_one_is_iterate_before_last(trained):
    m = trained["regime_diffusion"]
    f, _ = regime_batch(4, torch.Generator().manual_seed(5))
    with torch.no_grad():
        h0, h1 = _reference(m, f, 2, 0), _reference(m, f, 2, 1)
        s1 = m.sample(f, 1, torch.Generator().manual_seed(2), final_step=1)[0]
    assert (h0 - h1).abs().max() > 1e-4
    torch.testing.assert_close(s1, h1)
    fs = FastDiffusionSampler(m, batch=4, final_step=1)
    for step in (1, 0):
        out = fs(f, generator=torch.Generator().manual_seed(2), final_step=step)
        assert_within_float32_bound({"fast": out}, m, f, 1, 2, final_step=step)


def test_seeded_generator_is_deterministic(trained):
    m = trained["regime_diffusion"]
    f, _ = regime_batch(3, torch.Generator().manual_seed(0))
    a = m.sample(f, 2, torch.Generator().manual_seed(11))
    b = m.sample(f, 2, torch.Generator().manual_seed(11))
    c = m.sample(f, 2, torch.Generator().manual_seed(12))
    assert torch.equal(a, b) and not torch.equal(a, c)


@pytest.mark.parametrize("name", ["regime_diffusion", "diffusion"])  # diffusion: no encoder, empty weight lists
def test_torchscript_backend_matches_eager(trained, name):
    m = trained[name]
    f, _ = regime_batch(2, torch.Generator().manual_seed(0))
    eager, ts = FastDiffusionSampler(m, batch=2), FastDiffusionSampler(m, batch=2, backend="torchscript")
    noise = _noise_like_reference(eager, 3)
    assert_within_float32_bound({"torchscript": ts(f, noise=noise), "eager": eager(f, noise=noise)}, m, f, 1, 3)
    with pytest.raises(ValueError, match="backend"):
        FastDiffusionSampler(m, backend="tensorrt")
    with pytest.raises(ValueError, match="lowering must be one of"):
        FastDiffusionSampler(m, lowering="sparse")
    with pytest.raises(ValueError, match="lowering='taps' needs backend .*'compile'"):
        FastDiffusionSampler(m, backend="torchscript", lowering="taps")
    with pytest.raises(ValueError, match="backend 'native' runs 'taps'"):
        FastDiffusionSampler(m, backend="native", lowering="dense")
    with pytest.raises(ValueError, match="noise must have shape"):
        eager(f, noise=noise[:3])


@pytest.mark.parametrize("kw", [{}, dict(inference="ddim", inference_steps=5)])
def test_onnx_backend_matches_reference(trained, kw):
    pytest.importorskip("onnxruntime")
    m = trained["regime_diffusion"]
    if kw:
        m2 = build_model("regime_diffusion", SPEC, **{**m.config, **kw}).eval()
        m2.load_state_dict(m.state_dict())
        m = m2
    f, _ = regime_batch(3, torch.Generator().manual_seed(4))
    fs = FastDiffusionSampler(m, batch=3, backend="onnx", final_step=1)
    # the traced graph stores each weight matrix once (duplicates merged): unmerged it is ~20x the weights
    tensors = [t for v in vars(fs.core).values() for t in (v if isinstance(v, list) else [v]) if torch.is_tensor(t)]
    weight_bytes = 4 * sum(t.numel() for t in tensors + list(fs.core.buffers()))
    assert len(fs._fn.session_bytes(1)) < 1.5 * weight_bytes
    for step in (1, 0):
        out = fs(f, noise=_noise_like_reference(fs, 9), final_step=step)
        assert_within_float32_bound({"onnx": out}, m, f, 1, 9, final_step=step)


@pytest.mark.slow
@pytest.mark.parametrize("lowering", ["dense", "taps"])
def test_compile_backend_matches_reference(trained, lowering):
    """torch.compile of each lowering (taps: minutes of C++ compilation on a 2-core CPU) against the reference."""
    m = trained["regime_diffusion"]
    f, _ = regime_batch(2, torch.Generator().manual_seed(5))
    fs = FastDiffusionSampler(m, batch=2, backend="compile", final_step=1, lowering=lowering)
    assert_within_float32_bound({"compile": fs(f, noise=_noise_like_reference(fs, 3))}, m, f, 1, 3, final_step=1)


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason=(
    "fails since it was written (same numbers at c4bea89): regime 1.58 vs state-only 1.51 RMSE. The regime model "
    "ignores its condition here: flipping the history's regime leaves x0(x_k) unchanged at every k, because m is "
    "readable from x_k itself (it shifts all 64 entries of H) down to alpha_bar ~ 0.09; only the last two steps "
    "need the condition, where eps-prediction barely penalizes missing it, so the mode is picked by noise."))
def test_regime_conditioning_beats_state_only():
    """Needs a few thousand steps to get the K=20 chain accurate: slow (~1-2 min on a quiet 2-core CPU)."""
    trained = {n: train(n, 3000, batch=256, lr=1e-3) for n in ("regime_diffusion", "diffusion")}
    f, H = regime_batch(256, torch.Generator().manual_seed(99))
    rmse = {}
    for name, m in trained.items():
        with torch.no_grad():
            pred = m.sample(f, 4, torch.Generator().manual_seed(0)).mean(0)
        rmse[name] = (pred - H).pow(2).mean().sqrt().item()
    # state-only cannot see the sign of the residual: its error stays near 1; the regime model resolves it
    assert rmse["regime_diffusion"] < 0.6 * rmse["diffusion"], rmse
    assert rmse["diffusion"] > 0.7, rmse


def _normalizer():
    g = torch.Generator().manual_seed(0)
    return Normalizer(torch.randn(24, generator=g), 1 + torch.rand(24, generator=g),
                      torch.randn(8, generator=g), 1 + torch.rand(8, generator=g))


def test_torchscript_export_matches_package(trained, tmp_path):
    m, norm = trained["regime_diffusion"], _normalizer()
    out = export_artifact(Artifact(m, norm, m.spec, {"trained_steps": 60}), tmp_path / "m.pt")
    frames = norm.frame_mean + norm.frame_std * regime_batch(3, torch.Generator().manual_seed(1))[0]
    fs = FastDiffusionSampler(m, batch=3)
    noise = _noise_like_reference(fs, 2)
    torch.save({"frames": frames, "noise": noise}, tmp_path / "io.pt")
    # load and run in a fresh interpreter where importing aermani is impossible
    code = (
        "import sys, torch; sys.modules['aermani'] = None\n"
        f"m = torch.jit.load({str(out)!r}); io = torch.load({str(tmp_path / 'io.pt')!r})\n"
        "torch.save([m(io['frames'], io['noise'], k) for k in (0, 1)] + [m.n_noise], "
        f"{str(tmp_path / 'res.pt')!r})\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
    got0, got1, n_noise = torch.load(tmp_path / "res.pt")
    assert n_noise == 20
    for step, got in ((0, got0), (1, got1)):  # physical units: the references denormalized in float64
        assert_within_float32_bound({"exported": got}, m, norm.normalize_frames(frames), 1, 2, step,
                                    transform=norm.denormalize_h)


def test_export_refuses_an_untrained_model(trained, tmp_path):
    m, norm = trained["diffusion"], _normalizer()
    with pytest.raises(ValueError, match="untrained"):
        export_artifact(Artifact(m, norm, m.spec, {"trained_steps": 0}), tmp_path / "a.pt")
    with pytest.raises(ValueError, match="untrained"):
        export_artifact(Artifact(m, norm, m.spec, {}), tmp_path / "a.pt")
    assert not list(tmp_path.iterdir())


def test_export_cli_on_saved_artifact(trained, tmp_path, capsys):
    from aermani.runtime.artifact import save_artifact

    m, norm = trained["regime_diffusion"], _normalizer()
    save_artifact(tmp_path / "predictor", m, norm, SPEC, {"trained_steps": 60})
    assert export_main([str(tmp_path / "predictor"), str(tmp_path / "out.pt")]) == 0
    assert "rel err" in capsys.readouterr().out
    save_artifact(tmp_path / "untrained", m, norm, SPEC, {"trained_steps": 0})
    assert export_main([str(tmp_path / "untrained"), str(tmp_path / "x.pt")]) == 2


def test_onnx_export_runs_without_the_package(trained, tmp_path):
    pytest.importorskip("onnxruntime")
    m, norm = trained["regime_diffusion"], _normalizer()
    out = export_artifact(Artifact(m, norm, m.spec, {"trained_steps": 60}), tmp_path / "m.onnx", output_step=1)
    frames = norm.frame_mean + norm.frame_std * regime_batch(5, torch.Generator().manual_seed(1))[0]
    noise = _noise_like_reference(FastDiffusionSampler(m, batch=5), 2)  # another batch than traced (2)
    torch.save({"frames": frames, "noise": noise}, tmp_path / "io.pt")
    code = (
        "import sys, torch, onnxruntime as ort; sys.modules['aermani'] = None\n"
        f"io = torch.load({str(tmp_path / 'io.pt')!r}); s = ort.InferenceSession({str(out)!r})\n"
        "meta = s.get_modelmeta().custom_metadata_map\n"
        "h = s.run(None, {'frames': io['frames'].numpy(), 'noise': io['noise'].numpy()})[0]\n"
        f"torch.save([torch.from_numpy(h), meta], {str(tmp_path / 'res.pt')!r})\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
    got, meta = torch.load(tmp_path / "res.pt")
    assert meta["n_noise"] == "20" and meta["output_step"] == "1" and meta["horizon"] == "8"
    assert_within_float32_bound({"onnx": got}, m, norm.normalize_frames(frames), 1, 2, 1, transform=norm.denormalize_h)
    with pytest.raises(ValueError, match="output_step"):
        export_artifact(Artifact(m, norm, m.spec, {"trained_steps": 60}), tmp_path / "bad.onnx", output_step=2)
    assert not (tmp_path / "bad.onnx").exists()
