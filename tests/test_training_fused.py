"""train_path="fused" (accel/layers/fused, C++ kernels) against the reference layers: each fused layer, the whole
loss with every parameter gradient, a float64 gradcheck of the kernels, a Lightning run whose checkpoint the
reference path loads, the fall-backs where no C++ compiler builds the kernels or none builds them with OpenMP, and
the one OpenMP runtime they share with torch."""

import copy
import ctypes
import logging
import platform
import shutil
from pathlib import Path

import lightning as L
import pytest
import torch
import torch.nn.functional as F
from omegaconf import OmegaConf
from torch import nn

from aermani.accel import build as native_build
from aermani.data.datamodule import FlightDataModule
from aermani.errors import UserError
from aermani.accel.layers import fused as fused_ops
from aermani.models.base import WindowSpec, build_model
from aermani.training.run import build_module

from conftest import TINY_DATA, compose_config
from reference64 import error_ratio, float32_bound
from test_training_fast import (GRAD_STEPS, MODEL_CASES, SMALL, SPEC, _grads, assert_path_matches_reference,
                                grads64)
from aermani.vehicle import arm_vehicle

ARM = arm_vehicle()

pytestmark = pytest.mark.skipif(not (shutil.which("c++") or shutil.which("g++")), reason="no C++ compiler")


def _reference_layer(x, conv, norm, act, pad, film, res):
    """The layer as the models' reference forms write it, channel-major inside, channel-last in and out."""
    h = norm(conv(F.pad(x.transpose(1, 2), pad)))
    h = F.mish(h) if act == "mish" else torch.tanh(h)
    if film is not None:
        c = conv.out_channels
        h = h * (1 + film[:, :c, None]) + film[:, c:, None]
    h = h.transpose(1, 2)
    return h if res is None else h + res


def _layer_case(c_in, c_out, k, dilation, groups, pad, film: bool, res: bool, dtype, B=5, T=9):
    conv = nn.Conv1d(c_in, c_out, k, dilation=dilation).to(dtype)
    norm = nn.GroupNorm(groups, c_out).to(dtype)
    with torch.no_grad():  # away from GroupNorm's initial (1, 0) so its gradients are exercised
        norm.weight.uniform_(0.5, 1.5)
        norm.bias.normal_(0, 0.5)
    t_out = T + pad[0] + pad[1] - dilation * (k - 1)
    x = (2 * torch.randn(B, T, c_in, dtype=dtype) + 0.3).requires_grad_(True)
    f = torch.randn(B, 2 * c_out, dtype=dtype, requires_grad=True) if film else None
    r = torch.randn(B, t_out, c_out, dtype=dtype, requires_grad=True) if res else None
    return conv, norm, x, f, r


CASES = [  # (c_in, c_out, k, dilation, groups, pad, film, res, act): the U-Net's and the encoder's layers
    (6, 16, 3, 1, 8, (1, 1), True, False, "mish"),
    (16, 16, 3, 1, 8, (1, 1), False, True, "mish"),
    (12, 24, 5, 1, 4, (2, 2), True, True, "mish"),
    (24, 16, 3, 1, 8, (1, 1), False, False, "mish"),
    (7, 16, 3, 1, 8, (2, 0), False, False, "tanh"),
    (16, 16, 3, 2, 2, (4, 0), False, False, "tanh"),
    (32, 32, 3, 1, 8, (1, 1), True, True, "mish"),  # both widths multiples of 32: the in-place tap products
    (64, 32, 3, 2, 8, (4, 0), False, False, "tanh"),
    (32, 64, 5, 1, 8, (2, 2), False, True, "mish"),
]


def _layer_reference64(conv, norm, act, pad, x, f, r, g):
    """The reference layer in float64 on the same values: its output and the gradients of <output, g> by x, the
    weights, f and r; and the float32 bound's floor, one rounding per term of the longest sum (c_in * k)."""
    conv64, norm64 = copy.deepcopy(conv).double(), copy.deepcopy(norm).double()
    x64, f64, r64 = (None if t is None else t.detach().double().requires_grad_(True) for t in (x, f, r))
    y = _reference_layer(x64, conv64, norm64, act, pad, f64, r64)
    inputs = [x64, conv64.weight, conv64.bias, norm64.weight, norm64.bias] + [t for t in (f64, r64) if t is not None]
    return y.detach(), torch.autograd.grad(y, inputs, g.double()), conv.in_channels * conv.kernel_size[0]


def _assert_layers_within_bound(got: list, want: list, ref64: list, steps: int) -> None:
    """Each tensor of `got` (the fused layer's output, then its gradients) within the float32 bound of ref64,
    measured on the reference layer's `want`."""
    for i, (a, b, r) in enumerate(zip(got, want, ref64)):
        bound = float32_bound(r, b, steps, scale=float(r.abs().max()))
        assert max(error_ratio(a, r, bound), error_ratio(b, r, bound)) <= 1.0, i


@pytest.mark.parametrize("c_in, c_out, k, dilation, groups, pad, film, res, act", CASES)
def test_fused_layer_matches_the_reference_layer(c_in, c_out, k, dilation, groups, pad, film, res, act):
    """Output and every gradient of the fused layer and of the reference layer within the float32 bound of the
    reference layer in float64 (tests/reference64.py), for two seeds."""
    for seed in (0, 1):
        torch.manual_seed(seed)
        conv, norm, x, f, r = _layer_case(c_in, c_out, k, dilation, groups, pad, film, res, torch.float32)
        want = _reference_layer(x, conv, norm, act, pad, f, r)
        got = fused_ops.conv_gn_act(x, conv, norm, act, pad=pad, film=f, res=r)
        g = torch.randn_like(want)
        inputs = [x, conv.weight, conv.bias, norm.weight, norm.bias] + [t for t in (f, r) if t is not None]
        y64, grads64, steps = _layer_reference64(conv, norm, act, pad, x, f, r, g)
        _assert_layers_within_bound([got, *torch.autograd.grad(got, inputs, g)],
                                    [want, *torch.autograd.grad(want, inputs, g)], [y64, *grads64], steps)


@pytest.mark.parametrize("case", [CASES[0], CASES[5], CASES[6], CASES[8]])
def test_the_batch_split_over_threads_gives_the_same_layer(case):
    """At batch x length x width >= 2 * 16384 the C++ passes run in two parts; the result is the one-part one."""
    c_in, c_out, k, dilation, groups, pad, film, res, act = case
    torch.manual_seed(3)
    conv, norm, x, f, r = _layer_case(c_in, c_out, k, dilation, groups, pad, film, res, torch.float32, B=160, T=16)
    inputs = [x, conv.weight, conv.bias, norm.weight, norm.bias] + [t for t in (f, r) if t is not None]
    n = torch.get_num_threads()
    out = {}
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            y = fused_ops.conv_gn_act(x, conv, norm, act, pad=pad, film=f, res=r)
            out[threads] = [y, *torch.autograd.grad(y, inputs, torch.ones_like(y))]
    finally:
        torch.set_num_threads(n)
    want = _reference_layer(x, conv, norm, act, pad, f, r)
    want = [want, *torch.autograd.grad(want, inputs, torch.ones_like(want))]
    y64, grads64, steps = _layer_reference64(conv, norm, act, pad, x, f, r, torch.ones_like(want[0]))
    for threads in (1, 2):  # the parts' sums of the weight gradients run in another order: both within the bound
        _assert_layers_within_bound(out[threads], want, [y64, *grads64], steps)


@pytest.mark.parametrize("case", [CASES[0], CASES[2], CASES[5]])
def test_fused_kernels_pass_float64_gradcheck(case):
    c_in, c_out, k, dilation, groups, pad, film, res, act = case
    torch.manual_seed(1)
    conv, norm, x, f, r = _layer_case(c_in, c_out, k, dilation, groups, pad, film, res, torch.float64, B=3, T=6)
    params = [p.detach().clone().requires_grad_(True) for p in (conv.weight, conv.bias, norm.weight, norm.bias)]
    inputs = [x, *params] + [t for t in (f, r) if t is not None]
    assert torch.autograd.gradcheck(lambda *a: _functional(conv, norm, act, pad, film, res, *a), inputs)


def _functional(conv, norm, act, pad, film, res, x, w, b, gamma, beta, *extra):
    """fused_ops.conv_gn_act with the weights as explicit inputs (for gradcheck)."""
    it = iter(extra)
    return fused_ops._ConvGNAct.apply(
        x, w.permute(0, 2, 1).reshape(w.shape[0], -1), b, gamma, beta, next(it) if film else None,
        next(it) if res else None, fused_ops._Geometry(conv.kernel_size[0], *pad, 1, conv.dilation[0]),
        norm.num_groups, norm.eps, fused_ops.ACTS[act])


@pytest.mark.parametrize("name, kw", MODEL_CASES)
def test_fused_path_has_the_reference_loss_and_gradients(name, kw, one_thread):
    assert_path_matches_reference(name, kw, "fused")
    assert build_model(name, SPEC).config["train_path"] == "fused"  # the default: measured fastest on CPU


def test_lightning_run_on_the_fused_path_writes_a_checkpoint_the_reference_loads(tmp_path, one_thread):
    overrides = ["model=regime_diffusion", *TINY_DATA, f"data.root={tmp_path}/datasets", "model.val_samples=2",
                 "model.val_windows=32", "model.config.down_dims=[16,32]", "model.config.cond_dim=32",
                 "model.config.time_dim=16", f"paths.output_dir={tmp_path}"]
    cfg = compose_config("train", [*overrides, "model.config.train_path=fused"])
    spec = WindowSpec.from_cfg(cfg.window, **ARM.window_dims())
    module = build_module(cfg, spec)
    dm = FlightDataModule(OmegaConf.to_container(cfg.data, resolve=True), spec)
    trainer = L.Trainer(accelerator="cpu", devices=1, max_steps=3, logger=False, enable_progress_bar=False,
                        enable_model_summary=False, limit_val_batches=1, val_check_interval=3,
                        check_val_every_n_epoch=None, num_sanity_val_steps=0, gradient_clip_val=1.0,
                        default_root_dir=tmp_path, callbacks=[L.pytorch.callbacks.ModelCheckpoint(tmp_path)])
    trainer.fit(module, datamodule=dm)
    ckpt = torch.load(next(tmp_path.glob("*.ckpt")), weights_only=False)
    assert ckpt["global_step"] == 3
    ref = build_module(compose_config("train", [*overrides, "model.config.train_path=reference"]), spec)
    ref.normalizer = copy.deepcopy(dm.normalizer)  # as its setup() would take it from the same data
    assert set(ckpt["state_dict"]) == set(ref.state_dict())
    ref.load_state_dict(ckpt["state_dict"])
    batch = next(iter(dm.train_dataloader()))
    loss_ref, _ = _grads(ref.model.train(), batch["frames"], batch["H"], "reference")
    loss_fused, _ = _grads(module.model.train(), batch["frames"], batch["H"], "fused")
    loss64, _ = grads64(ref.model.train(), batch["frames"], batch["H"])
    bound = float32_bound(loss64, loss_ref, GRAD_STEPS, scale=float(loss64))
    assert max(error_ratio(loss_fused, loss64, bound), error_ratio(loss_ref, loss64, bound)) <= 1.0


def test_without_a_compiler_the_fused_path_falls_back_to_the_reference_once(tmp_path, monkeypatch, caplog):
    monkeypatch.setattr(fused_ops, "_LIB", None)
    monkeypatch.setattr(fused_ops, "_MISSING", None)
    monkeypatch.setenv("CXX", str(tmp_path / "no-such-compiler"))
    torch.manual_seed(0)
    model = build_model("diffusion", SPEC, train_path="fused", **SMALL).train()
    frames, H = torch.randn(8, 11, 24), torch.randn(8, 8, 8)
    with caplog.at_level(logging.WARNING, logger=fused_ops.__name__):
        loss_fused = _grads(model, frames, H, None)[0]
        _grads(model, frames, H, None)
    lines = [r.getMessage() for r in caplog.records if r.name == fused_ops.__name__]
    assert len(lines) == 1 and "falls back to the reference" in lines[0] and "no-such-compiler" in lines[0]
    torch.testing.assert_close(loss_fused, _grads(model, frames, H, "reference")[0], rtol=0, atol=0)


def test_bad_train_path_names_the_allowed_ones():
    with pytest.raises(ValueError, match=r"train_path must be one of \('reference', 'fast', 'fused'\)"):
        build_model("regime_diffusion", SPEC, train_path="fastest")


def test_off_cpu_the_fused_path_warns_once_and_defers_to_the_reference(monkeypatch, caplog):
    monkeypatch.setattr(fused_ops, "_WARNED", set())
    with caplog.at_level(logging.WARNING, logger=fused_ops.__name__):
        assert not fused_ops.usable("cuda") and not fused_ops.usable(torch.device("cuda", 0))
    lines = [r.getMessage() for r in caplog.records if r.name == fused_ops.__name__]
    assert len(lines) == 1 and "CPU only" in lines[0] and "cuda" in lines[0]
    assert fused_ops.usable("cpu")


def test_fused_kernels_refuse_other_dtypes_by_name():
    conv, norm = nn.Conv1d(4, 8, 3, padding=1).bfloat16(), nn.GroupNorm(2, 8).bfloat16()
    with pytest.raises(TypeError, match=r"float32 or float64 tensors, got torch.bfloat16"):
        fused_ops.conv_gn_act(torch.randn(2, 5, 4, dtype=torch.bfloat16), conv, norm, "mish")


def test_a_compiler_without_openmp_builds_the_same_kernels_for_one_thread(tmp_path, monkeypatch, caplog):
    cxx = native_build.compiler("this test")
    fake = tmp_path / "cxx-without-openmp"  # refuses -fopenmp as Apple's clang does, else the real compiler
    fake.write_text(f'#!/bin/sh\nfor a in "$@"; do [ "$a" = -fopenmp ] && {{ echo "unsupported option" >&2; '
                    f'exit 1; }}; done\nexec {cxx} "$@"\n')
    fake.chmod(0o755)
    torch.manual_seed(0)
    x, conv, norm = torch.randn(64, 8, 32), nn.Conv1d(32, 32, 3, padding=1), nn.GroupNorm(8, 32)
    want = fused_ops.conv_gn_act(x, conv, norm, "mish")
    monkeypatch.setattr(fused_ops, "_LIB", None)
    monkeypatch.setenv("CXX", str(fake))
    monkeypatch.setenv("AERMANI_NATIVE_CACHE", str(tmp_path / "cache"))
    with caplog.at_level(logging.WARNING, logger=fused_ops.__name__):
        got = fused_ops.conv_gn_act(x, conv, norm, "mish")
    assert any("-fopenmp failed" in r.getMessage() for r in caplog.records)
    assert list((tmp_path / "cache").rglob("train_ops-*.so"))  # built afresh, without OpenMP
    torch.testing.assert_close(got, want, rtol=0, atol=0)  # the same parts and sums, on one thread


TORCH_CPU = Path(torch.__file__).parent / "lib" / "libtorch_cpu.so"


@pytest.mark.skipif(not TORCH_CPU.exists(), reason="torch's CPU library under another name (not Linux)")
def test_the_fused_kernels_run_on_torchs_openmp_runtime_not_a_second_one():
    ours, torchs = fused_ops.library(), ctypes.CDLL(str(TORCH_CPU))  # torch's: the handle already loaded
    entry = [ctypes.cast(lib.GOMP_parallel, ctypes.c_void_p).value for lib in (ours, torchs)]
    assert entry[0] == entry[1]  # one pool: a second runtime would spin against torch's for the same cores


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="x86-64 targets")
def test_native_march_builds_for_the_named_target_into_its_own_cache_entry(tmp_path, monkeypatch):
    """AERMANI_NATIVE_MARCH=x86-64-v2 builds for that target (no AVX, whatever this CPU has) into its own cache
    entry; a value that is no target name is refused naming the variable before any compiler runs."""
    source = tmp_path / "avx.cpp"
    source.write_text('extern "C" int aermani_has_avx() {\n#ifdef __AVX__\nreturn 1;\n#else\nreturn 0;\n#endif\n}\n')
    monkeypatch.setenv("AERMANI_NATIVE_CACHE", str(tmp_path / "cache"))
    this_cpu_has_avx = " avx " in Path("/proc/cpuinfo").read_text().replace("\n", " ")
    for target, avx in (("", this_cpu_has_avx), ("native", this_cpu_has_avx), ("x86-64-v2", False)):
        monkeypatch.setenv(native_build.MARCH_ENV, target)
        assert bool(native_build.load(source, "this test").aermani_has_avx()) == avx, target
    assert len(list((tmp_path / "cache").rglob("avx-*.so"))) == 2  # unset and native: one entry; v2 its own
    monkeypatch.setenv(native_build.MARCH_ENV, "x86-64 -O0")
    with pytest.raises(UserError, match=r"AERMANI_NATIVE_MARCH='x86-64 -O0' is not a -march target"):
        native_build.load(source, "this test")


# -- GPT-2's GELU ----------------------------------------------------------------------------------------------------
def test_fused_gelu_tanh_is_torchs_tanh_gelu_in_float64_and_within_float32_rounding():
    x = torch.cat([torch.linspace(-12, 12, 4001, dtype=torch.float64),
                   torch.tensor([-1e4, -100.0, -30.0, 0.0, 30.0, 100.0, 1e4], dtype=torch.float64)])
    x64 = x.clone().requires_grad_()
    want = F.gelu(x64, approximate="tanh")
    (want_grad,) = torch.autograd.grad(want, x64, torch.ones_like(want))
    for dtype, tol in ((torch.float64, 1e-12), (torch.float32, 1e-5)):
        xd = x.to(dtype).requires_grad_()
        got = fused_ops.FusedLayers.mlp_act(None, xd)
        (grad,) = torch.autograd.grad(got, xd, torch.ones_like(got))
        assert got.dtype == dtype
        torch.testing.assert_close(got.double(), want.detach(), rtol=tol, atol=tol)
        torch.testing.assert_close(grad.double(), want_grad, rtol=tol, atol=tol)


@pytest.mark.parametrize("per", [1, 4])
def test_gpt2_fused_train_path_has_the_reference_loss_and_gradients(per, one_thread):
    assert fused_ops.usable()
    torch.manual_seed(0)
    model = build_model("gpt2", SPEC, n_layer=2, n_embd=32, n_head=2, frames_per_token=per).train()
    frames, H = 2 * torch.randn(64, 11, 24), torch.randn(64, 8, 8)

    def loss_and_grads(m, path):
        dtype = next(m.parameters()).dtype
        loss = m.loss(frames.to(dtype), H.to(dtype), path)["loss"]
        return [loss, *torch.autograd.grad(loss, [p for n, p in m.named_parameters() if "wte" not in n])]

    fused, ref = loss_and_grads(model, "fused"), loss_and_grads(model, "reference")
    ref64 = loss_and_grads(copy.deepcopy(model).double(), "reference")
    for a, b, r in zip(fused, ref, ref64):  # both within the float32 bound of float64 (tests/reference64.py)
        bound = float32_bound(r, b, GRAD_STEPS, scale=float(r.abs().max()))
        assert max(error_ratio(a, r, bound), error_ratio(b, r, bound)) <= 1.0
    assert build_model("gpt2", SPEC).config["train_path"] == "fused"  # the default
