"""Per-model behaviour of the baselines (mlp, gp, gpt2, sysid, linear) beyond the shared contract."""

from __future__ import annotations

import copy

import pytest
import torch

from aermani.models.base import WindowSpec, build_model
from aermani.vehicle import arm_vehicle

from reference64 import error_ratio, float32_bound

ARM = arm_vehicle()

SPEC = WindowSpec(**ARM.window_dims())


pytestmark = pytest.mark.usefixtures("one_thread")


def _frames(n, seed=0):
    return torch.randn(n, SPEC.history + 1, SPEC.frame_dim, generator=torch.Generator().manual_seed(seed))


def _fit(model, frames, H, lr: float, steps: int) -> None:
    """Adam on the model's own loss, full batch."""
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    for _ in range(steps):
        loss = model.loss(frames, H)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()


# -- mlp ------------------------------------------------------------------------------------
def test_mlp_spectral_norm_bounds_each_layer_and_the_network():
    torch.manual_seed(0)
    model = build_model("mlp", SPEC, hidden=[64, 64], lipschitz=4.0)
    frames = _frames(128)
    H = 5 * torch.randn(128, SPEC.horizon, SPEC.h_dim)  # large targets push the weights to grow
    _fit(model, frames, H, lr=1e-2, steps=30)
    model.eval()
    for lin in model.linear_layers():
        sigma = torch.linalg.matrix_norm(lin.weight.detach(), ord=2)
        assert sigma == pytest.approx(1.0, abs=0.05)
    # Network-level bound: ||f(x) - f(y)|| <= lipschitz * ||x - y||.
    x, y = _frames(256, 1), _frames(256, 2)
    with torch.no_grad():
        df = (model.predict(x) - model.predict(y)).flatten(1).norm(dim=1)
    dx = (x[:, -1] - y[:, -1]).norm(dim=1)
    assert (df <= 4.0 * 1.05 * dx).all()


def test_mlp_without_spectral_norm_is_unconstrained_and_bad_config_raises():
    model = build_model("mlp", SPEC, hidden=[16], spectral_norm=False)
    assert not hasattr(model.linear_layers()[0], "parametrizations")
    with pytest.raises(ValueError, match="hidden"):
        build_model("mlp", SPEC, hidden=[])


# -- gp -------------------------------------------------------------------------------------
def test_gp_predictive_std_positive_and_smaller_near_data():
    torch.manual_seed(0)
    n = 200
    frames = torch.zeros(n, SPEC.history + 1, SPEC.frame_dim)  # a 2-D problem embedded in the 24-D frame
    frames[:, :, :2] = 2 * torch.rand(n, 1, 2) - 1
    x = frames[:, -1]
    h = torch.sin(2 * x[:, :1]) + 0.5 * x[:, 1:2]
    H = (h.repeat(1, SPEC.h_dim) + 0.05 * torch.randn(n, SPEC.h_dim)).unsqueeze(1).repeat(1, SPEC.horizon, 1)
    model = build_model("gp", SPEC, num_inducing=32)
    model.prepare(frames, H, num_train=n)
    _fit(model, frames, H, lr=0.1, steps=100)
    model.eval()
    far = frames.clone()
    far[:, :, :2] += 3.0
    with torch.no_grad():
        std_near, std_far = model.predictive_std(frames), model.predictive_std(far)
        draws = model.sample(frames, 400, torch.Generator().manual_seed(0))
        mean = model.predict(frames)
    assert (std_near > 0).all() and (std_far > 0).all()
    assert (std_near.mean((0, 1)) < 0.5 * std_far.mean((0, 1))).all()
    # The noise floor is part of the predictive std.
    noise_std = model.likelihood.task_noises.detach().sqrt()
    assert (std_near[:, 0] >= noise_std - 1e-5).all()
    # Samples are drawn from that predictive: empirical spread matches it, one draw is held over S.
    assert torch.allclose(draws.std(0)[:, 0], std_near[:, 0], rtol=0.2)
    assert torch.allclose(draws[:, :, 0], draws[:, :, -1])
    assert torch.mean((mean - H) ** 2) < 0.05 * torch.mean(H**2)


def test_gp_needs_num_train_and_validates_config():
    model = build_model("gp", SPEC, num_inducing=8)
    with pytest.raises(ValueError, match="prepare"):
        model.loss(_frames(4), torch.zeros(4, SPEC.horizon, SPEC.h_dim))
    with pytest.raises(ValueError, match="kernel"):
        build_model("gp", SPEC, kernel="cubic")


# -- gpt2 -----------------------------------------------------------------------------------
GPT2_STEPS = 16  # the float32 bound's floor: a few roundings per op of the two blocks, forward and backward


def _gpt2():
    torch.manual_seed(0)
    return build_model("gpt2", SPEC, n_layer=2, n_embd=32, n_head=2).eval()


def test_gpt2_is_causal_over_frames_and_horizon_tokens():
    model = _gpt2()
    frames = _frames(4)
    H_prev = torch.randn(4, SPEC.horizon - 1, SPEC.h_dim)
    j = 5
    changed = frames.clone()
    changed[:, j] += 3.0
    with torch.no_grad():
        a, b = model.hidden(frames, H_prev), model.hidden(changed, H_prev)
        H_changed = H_prev.clone()
        H_changed[:, 2] += 3.0
        c = model.hidden(frames, H_changed)
    torch.testing.assert_close(a[:, :j], b[:, :j])
    assert not torch.allclose(a[:, j:], b[:, j:])
    k = SPEC.history + 1 + 2  # token index of H_prev[:, 2]
    torch.testing.assert_close(a[:, :k], c[:, :k])
    assert not torch.allclose(a[:, k:], c[:, k:])


def test_gpt2_autoregressive_predict_matches_teacher_forcing_on_its_own_outputs():
    """An identity of the algorithm, so checked in float64 (to ~1e-15, float32 rounding would blur it)."""
    model = _gpt2().double()
    frames = _frames(3).double()
    with torch.no_grad():
        pred = model.predict(frames)
        forced = model._teacher_forced(frames, pred)
    torch.testing.assert_close(pred, forced, atol=1e-12, rtol=1e-12)


def test_gpt2_fused_gelu_has_gpt2s_gelu_new_loss_and_gradients():
    from transformers.activations import NewGELUActivation

    model = _gpt2()
    original = copy.deepcopy(model)
    for block in original.transformer.h:  # GPT-2's own activation, the formula written out elementwise
        block.mlp.act = NewGELUActivation()
    frames, H = _frames(16), torch.randn(16, SPEC.horizon, SPEC.h_dim)
    out = []  # the fused model's and gelu_new's loss and gradients, then gelu_new's in float64
    runs = ((model, None), (original, "reference"), (copy.deepcopy(original).double(), "reference"))
    for m, path in runs:  # reference: the loss runs the modules' own activation (the fused path, the C++ GELU)
        dtype = next(m.parameters()).dtype
        loss = m.loss(frames.to(dtype), H.to(dtype), path)["loss"]
        out.append([loss, *torch.autograd.grad(loss, [p for p in m.parameters() if p.requires_grad],
                                               allow_unused=True)])
    for fused, new, ref64 in zip(*out):  # each within the float32 bound of float64 (tests/reference64.py)
        if fused is not None:
            bound = float32_bound(ref64, new, GPT2_STEPS, scale=float(ref64.abs().max()))
            assert max(error_ratio(fused, ref64, bound), error_ratio(new, ref64, bound)) <= 1.0
    assert type(model.transformer.h[0].mlp.act).__name__ != "NewGELUActivation"


def test_gpt2_builds_without_any_download(monkeypatch):
    import huggingface_hub
    import transformers

    def refuse(*a, **k):
        raise AssertionError("a pretrained-weight download was attempted")

    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setattr(transformers.GPT2Model, "from_pretrained", classmethod(refuse))
    monkeypatch.setattr(transformers.GPT2Config, "from_pretrained", classmethod(refuse))
    monkeypatch.setattr(huggingface_hub, "hf_hub_download", refuse)
    model = _gpt2()
    cfg = model.transformer.config
    assert (cfg.n_layer, cfg.n_embd, cfg.n_head) == (2, 32, 2)
    assert cfg.resid_pdrop == cfg.attn_pdrop == cfg.embd_pdrop == 0.0
    assert cfg.n_positions >= SPEC.history + SPEC.horizon
    with pytest.raises(ValueError, match="n_embd"):
        build_model("gpt2", SPEC, n_embd=30, n_head=4)


# -- sysid ----------------------------------------------------------------------------------
def test_sysid_recovers_a_sparse_polynomial_and_trig_law():
    n = 2000
    g = torch.Generator().manual_seed(0)
    frames = torch.randn(n, SPEC.history + 1, SPEC.frame_dim, generator=g)
    x = frames[:, -1]
    # Normalizer stats: physical angle = normalized * 0.5 + 0.2.
    mean, std = torch.zeros(SPEC.frame_dim), torch.ones(SPEC.frame_dim)
    mean[3:8], std[3:8] = 0.2, 0.5
    roll = x[:, 3] * 0.5 + 0.2
    h0 = 0.3 + 1.5 * x[:, 0] - 0.7 * x[:, 3] * x[:, 10]
    h1 = 0.8 * torch.sin(roll) + 0.4 * x[:, 20] ** 2
    H = torch.zeros(n, SPEC.h_dim)
    H[:, 0], H[:, 1] = h0, h1
    H = H + 1e-3 * torch.randn(n, SPEC.h_dim, generator=g)
    H = H.unsqueeze(1).repeat(1, SPEC.horizon, 1)

    model = build_model("sysid", SPEC, degree=2, threshold=0.05, alpha=1e-3)
    model.set_frame_stats(mean, std)
    model.prepare(frames, H, num_train=n)
    names = model.feature_names()
    coef = model.coef
    assert coef.shape == (len(names), SPEC.h_dim)
    expected = torch.zeros_like(coef)
    for term, col, val in (("1", 0, 0.3), ("x", 0, 1.5), ("roll*dz", 0, -0.7),
                           ("sin(roll)", 1, 0.8), ("tau5*tau5", 1, 0.4)):
        expected[names.index(term), col] = val
    torch.testing.assert_close(coef, expected, atol=0.02, rtol=0)
    assert int((coef != 0).sum()) == 5  # every other library term is exactly zero
    with pytest.raises(ValueError, match="before prepare"):
        model.set_frame_stats(mean, std)
    with torch.no_grad():
        err = model.predict(frames) - H
    assert err.abs().max() < 0.02


def test_sysid_library_size_and_bad_config():
    m = build_model("sysid", SPEC, degree=1, trig=False)
    assert m.library(torch.randn(3, SPEC.frame_dim)).shape == (3, 1 + SPEC.frame_dim)
    m2 = build_model("sysid", SPEC, degree=2, trig=True)
    assert len(m2.feature_names()) == 1 + 24 + 300 + 10
    with pytest.raises(ValueError, match="degree"):
        build_model("sysid", SPEC, degree=5)


# -- linear ---------------------------------------------------------------------------------
def _linear_system(n, inputs, seed=0):
    """Windows and a horizon that is an exact affine function of the inputs the model sees."""
    frames = _frames(n, seed)
    x = frames[:, -1] if inputs == "frame" else frames.flatten(1)
    g = torch.Generator().manual_seed(seed + 100)
    W = torch.randn(x.shape[1], SPEC.horizon * SPEC.h_dim, generator=g)
    b = torch.randn(SPEC.horizon * SPEC.h_dim, generator=g)
    return frames, (x @ W + b).view(n, SPEC.horizon, SPEC.h_dim), W, b


@pytest.mark.parametrize("inputs", ["frame", "window"])
def test_linear_fits_a_known_linear_system_exactly(inputs):
    frames, H, W, b = _linear_system(600, inputs)
    model = build_model("linear", SPEC, inputs=inputs, alpha=0.0)
    model.prepare(frames, H, num_train=len(frames))
    assert torch.allclose(model.weight.double(), W.double(), atol=1e-4)
    assert torch.allclose(model.bias.double(), b.double(), atol=1e-4)
    test_frames = _frames(50, seed=7)  # unseen windows under the same law
    x = test_frames[:, -1] if inputs == "frame" else test_frames.flatten(1)
    want = (x @ W + b).view(-1, SPEC.horizon, SPEC.h_dim)
    assert torch.allclose(model.predict(test_frames), want, atol=1e-3)


def test_linear_frame_model_ignores_history_and_window_model_uses_it():
    frames, H, _, _ = _linear_system(600, "window")
    frame_model = build_model("linear", SPEC, inputs="frame", alpha=0.0)
    window_model = build_model("linear", SPEC, inputs="window", alpha=0.0)
    for m in (frame_model, window_model):
        m.prepare(frames, H, num_train=len(frames))
    mse = {k: torch.mean((m.predict(frames) - H) ** 2).item() for k, m in (("f", frame_model), ("w", window_model))}
    assert mse["w"] < 1e-6 < 0.5 * mse["f"]  # the law reads old frames: only the window model can fit it
    changed = frames.clone()
    changed[:, 0] += 1.0
    assert torch.equal(frame_model.predict(changed), frame_model.predict(frames))


def test_linear_ridge_shrinks_and_bad_config():
    frames, H, W, _ = _linear_system(600, "frame")
    model = build_model("linear", SPEC, inputs="frame", alpha=10.0)
    model.prepare(frames, H, num_train=len(frames))
    assert model.weight.norm() < 0.5 * W.norm()
    with pytest.raises(ValueError, match="inputs='pixels'"):
        build_model("linear", SPEC, inputs="pixels")
    with pytest.raises(ValueError, match="alpha must be >= 0"):
        build_model("linear", SPEC, alpha=-1.0)
