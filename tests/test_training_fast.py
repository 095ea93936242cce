"""The fast training path (accel/layers/fast) against the reference layers, and the validation score: a fixed
evenly spaced subset, the mean of N draws as the point estimate, synced across DDP ranks."""

import copy
import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch
from torch import nn

from aermani.data.datamodule import evenly_spaced
from aermani.accel.layers import fast as fast_ops
from aermani.models.base import WindowSpec, build_model
from aermani.vehicle import arm_vehicle

from conftest import ROOT, compose_config
from reference64 import error_ratio, float32_bound, float32_normals, reverse_process

ARM = arm_vehicle()

SPEC = WindowSpec(history=10, horizon=8, **ARM.window_dims())
SMALL = dict(down_dims=[16, 32], cond_dim=32, time_dim=16)


def _grads(model, frames, H, path):
    torch.manual_seed(7)  # the same eps and diffusion steps on both paths
    loss = model.loss(frames, H, path)["loss"]
    return loss, torch.autograd.grad(loss, list(model.parameters()))


MODEL_CASES = [
    ("regime_diffusion", {}),
    ("diffusion", {}),
    ("regime_diffusion", dict(down_dims=[16, 32, 32], depth=2, mid_blocks=1, kernel_size=5, encoder_pool="last")),
]


# floor of the gradients' float32 bound: a few roundings per layer, forward and backward, through ~10 layers
GRAD_STEPS = 32


def grads64(model, frames, H):
    """The reference path's loss and gradients in float64 (a copy of the model; the float32 run's noise)."""
    with float32_normals():
        return _grads(copy.deepcopy(model).double(), frames.double(), H.double(), "reference")


def assert_loss_and_grads_within_bound(model, frames, H, path: str) -> torch.Tensor:
    """The loss and every parameter gradient of `path` and of the reference path, for the same batch and noise,
    within the float32 bound (tests/reference64.py) of the reference path in float64; the reference loss."""
    loss_ref, g_ref = _grads(model, frames, H, "reference")
    loss, g = _grads(model, frames, H, path)
    loss64, g64 = grads64(model, frames, H)
    names = ["loss", *(pname for pname, _ in model.named_parameters())]
    for name, a, b, r in zip(names, [loss, *g], [loss_ref, *g_ref], [loss64, *g64]):
        bound = float32_bound(r, b, GRAD_STEPS, scale=float(r.abs().max()))
        assert max(error_ratio(a, r, bound), error_ratio(b, r, bound)) <= 1.0, name
    return loss_ref


def assert_path_matches_reference(name: str, kw: dict, path: str) -> None:
    """assert_loss_and_grads_within_bound on a batch of 64, and another init's loss differs."""
    torch.manual_seed(0)
    model = build_model(name, SPEC, **{**SMALL, **kw}).train()
    frames, H = 2 * torch.randn(64, 11, 24), 2 * torch.randn(64, 8, 8)
    loss_ref = assert_loss_and_grads_within_bound(model, frames, H, path)
    other = build_model(name, SPEC, **{**SMALL, **kw}).train()  # another init: the comparison can fail
    assert not torch.allclose(_grads(other, frames, H, path)[0], loss_ref)


@pytest.mark.parametrize("name, kw", MODEL_CASES)
def test_fast_path_has_the_reference_loss_and_gradients(name, kw, one_thread):
    assert_path_matches_reference(name, kw, "fast")


@pytest.mark.parametrize("k, stride, dilation, pad", [(3, 1, 1, (1, 1)), (3, 2, 1, (1, 1)), (3, 1, 2, (4, 0)),
                                                      (5, 1, 1, (2, 2)), (1, 1, 1, (0, 0))])
def test_conv_as_one_matmul_matches_conv1d(k, stride, dilation, pad):
    torch.manual_seed(1)
    conv = nn.Conv1d(6, 10, k, stride=stride, dilation=dilation).double()
    x = torch.randn(4, 6, 11, dtype=torch.float64, requires_grad=True)
    want = conv(nn.functional.pad(x, pad))
    got = fast_ops.conv1d(x, conv, *pad)
    torch.testing.assert_close(got, want)
    g = torch.randn_like(want)
    torch.testing.assert_close(torch.autograd.grad(got, [x, conv.weight], g),
                               torch.autograd.grad(want, [x, conv.weight], g))


def test_upsampler_and_mish_match_torch():
    torch.manual_seed(2)
    up = nn.ConvTranspose1d(6, 5, 4, stride=2, padding=1).double()
    x = torch.randn(3, 6, 4, dtype=torch.float64)
    torch.testing.assert_close(fast_ops.conv_transpose1d_x2(x, up), up(x))
    with pytest.raises(ValueError, match="kernel 4, stride 2, padding 1"):
        fast_ops.conv_transpose1d_x2(x, nn.ConvTranspose1d(6, 5, 3, stride=2, padding=1).double())
    z = torch.cat([torch.linspace(-60, 60, 2001), torch.randn(500) * 3]).double().requires_grad_(True)
    torch.testing.assert_close(fast_ops.mish(z), nn.functional.mish(z))
    torch.testing.assert_close(torch.autograd.grad(fast_ops.mish(z).sum(), z)[0],
                               torch.autograd.grad(nn.functional.mish(z).sum(), z)[0])


def test_bad_train_path_is_refused():
    with pytest.raises(ValueError, match="train_path must be one of"):
        build_model("regime_diffusion", SPEC, train_path="quick")
    with pytest.raises(ValueError, match="train_path must be one of"):
        build_model("diffusion", SPEC).loss(torch.zeros(2, 11, 24), torch.zeros(2, 8, 8), path="quick")


def test_validation_subset_is_evenly_spaced_and_fixed():
    ends = np.arange(100, 1100)
    pick = evenly_spaced(ends, 50)
    assert len(pick) == 50 and len(np.unique(pick)) == 50
    assert pick[0] == ends[0] and pick[-1] == ends[-1]
    assert np.ptp(np.diff(pick)) <= 1  # even gaps over the whole range, not the first 50
    np.testing.assert_array_equal(evenly_spaced(ends, 50), pick)
    assert evenly_spaced(ends, None) is ends and evenly_spaced(ends, 5000) is ends
    with pytest.raises(ValueError, match="val_windows must be >= 1"):
        evenly_spaced(ends, 0)


def lit_module(name: str, **options):
    """The training module as train.py builds it from model=<name> (conf/model/_module.yaml's options), with the
    small model config SMALL and these options changed."""
    from aermani.training.run import build_module

    cfg = compose_config("train", [f"model={name}", "seed=0"])
    for key, value in SMALL.items():
        cfg.model.config[key] = value
    return build_module(cfg, SPEC, **options)


def test_validation_scores_the_mean_of_n_draws(one_thread):
    n = 8
    torch.manual_seed(0)
    module = lit_module("regime_diffusion", val_samples=n, val_backend="eager")
    frames, H = torch.randn(32, 11, 24), torch.randn(32, 8, 8)
    module.on_validation_epoch_start()
    module.validation_step({"frames": frames, "H": H}, batch_idx=3)
    draws = module.ema.sample(frames, n, torch.Generator().manual_seed(3))  # val_seed 0 + batch 3
    want = (draws.mean(0)[:, 0] - H[:, 0]).double().pow(2).mean(0).sqrt()
    single = (draws[0, :, 0] - H[:, 0]).double().pow(2).mean(0).sqrt()
    torch.testing.assert_close(module.val_err.compute(), want, rtol=1e-4, atol=1e-6)
    torch.testing.assert_close(module.val_err_1.compute(), single, rtol=1e-4, atol=1e-6)
    assert float(single.mean()) > 1.1 * float(want.mean())  # one draw would score worse: the test can fail
    assert module.val_err.compute().shape == (len(ARM.h_names),)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_validation_draws_through_the_fast_sampler_are_the_reference_loops(one_thread, seed):
    """The fast sampler's draws (native where it builds) and the reference loop's, each against the same loop in
    float64 within the float32 bound of tests/reference64.py (K = 20 chained steps), on 32 windows x 3 draws."""
    torch.manual_seed(seed)
    module = lit_module("regime_diffusion", val_samples=3, val_backend="auto")
    frames = torch.randn(32, 11, 24, generator=torch.Generator().manual_seed(100 + seed))
    module.on_validation_epoch_start()
    got = module.draws(frames, torch.Generator().manual_seed(seed))
    want = module.ema.sample(frames, 3, torch.Generator().manual_seed(seed))
    assert torch.equal(reverse_process(module.ema, frames, 3, seed, torch.float32), want)  # the same noise
    ref64 = reverse_process(module.ema, frames, 3, seed)
    bound = float32_bound(ref64, want, steps=20)
    assert error_ratio(got, ref64, bound) <= 1.0
    assert error_ratio(want, ref64, bound) <= 1.0
    assert error_ratio(module.ema.sample(frames, 3, torch.Generator().manual_seed(seed + 1)), ref64, bound) > 1.0


def test_ema_update_is_the_warmed_up_lerp_of_every_weight():
    torch.manual_seed(0)
    module = lit_module("regime_diffusion", ema_decay=0.999)
    with torch.no_grad():
        for p in module.model.parameters():
            p.add_(torch.randn_like(p))  # the live weights move away from the EMA copy
    before = [p.clone() for p in module.ema.parameters()]
    module.on_train_start()  # lists the tensors once, as the Trainer calls it
    module.on_train_batch_end(None, None, 0)  # global_step 0: decay = min(0.999, 1 / 10)
    for old, new, live in zip(before, module.ema.parameters(), module.model.parameters()):
        assert torch.equal(new, old.lerp(live, 1.0 - 0.1))
    assert not torch.equal(before[0], next(module.ema.parameters()))


def test_the_diffusion_models_fused_adam_takes_the_foreach_steps():
    """conf/model/diffusion.yaml's fused Adam (one kernel per update) moves the weights as the multi-tensor one."""
    import yaml

    opt_cfg = yaml.safe_load((ROOT / "conf" / "model" / "diffusion.yaml").read_text())["optimizer"]
    assert opt_cfg.get("fused") is True
    torch.manual_seed(0)
    models = [build_model("regime_diffusion", SPEC, **SMALL) for _ in range(2)]
    models[1].load_state_dict(models[0].state_dict())
    models.append(copy.deepcopy(models[1]).double())  # the multi-tensor steps in float64: the reference
    start = [p.clone() for p in models[0].parameters()]
    opts = [torch.optim.Adam(m.parameters(), lr=1e-2, **kind) for m, kind in zip(models, ({"fused": True},
                                                                                       {"foreach": True},
                                                                                       {"foreach": True}))]
    frames, H = torch.randn(32, 11, 24), torch.randn(32, 8, 8)
    for step in range(5):
        for m, opt in zip(models, opts):
            dtype = next(m.parameters()).dtype
            torch.manual_seed(step)
            opt.zero_grad()
            with float32_normals():
                m.loss(frames.to(dtype), H.to(dtype), "reference")["loss"].backward()
            opt.step()
    for (name, a), b, r in zip(models[0].named_parameters(), models[1].parameters(), models[2].parameters()):
        bound = float32_bound(r.detach(), b, steps=5)  # 5 steps of float32 roundings of the weights
        assert max(error_ratio(a, r, bound), error_ratio(b, r, bound)) <= 1.0, name
    assert not torch.allclose(next(models[0].parameters()), start[0])  # five steps moved the weights


def test_validation_settings_are_checked():
    with pytest.raises(ValueError, match="val_samples must be >= 1"):
        lit_module("diffusion", val_samples=0)
    with pytest.raises(ValueError, match="val_windows must be >= 1 or null"):
        lit_module("diffusion", val_windows=0)


@pytest.mark.slow
def test_ddp_ranks_log_one_synced_validation_score_and_draw_their_own_noise(tmp_path):
    env = {**os.environ, "WANDB_MODE": "offline", "OMP_NUM_THREADS": "1", "AERMANI_ROOT": str(tmp_path)}
    proc = subprocess.run([sys.executable, str(ROOT / "tests" / "ddp_val_sync.py"), str(tmp_path),
                           str(tmp_path / "datasets")], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-4000:]
    r0, r1 = (json.loads((tmp_path / f"rank{r}.json").read_text()) for r in (0, 1))
    assert r0["world"] == r1["world"] == 2
    assert r0["val/rmse_norm"] == pytest.approx(r1["val/rmse_norm"], abs=1e-6)
    assert r0["local_n"] > 0 and r1["local_n"] > 0  # each rank scored its own share of the windows
    assert r0["local_rmse_norm"] != pytest.approx(r1["local_rmse_norm"], abs=1e-6)
    assert r0["rng"] != r1["rng"]  # the ranks draw different diffusion noise
