"""The baselines' faster computations against the libraries' own: GPT-2's lean engine and first-step prediction,
the GP's natural-gradient q(u), its cached predictive mean and the loading of Cholesky-form states."""

from __future__ import annotations

import pytest
import torch

from aermani.models.base import WindowSpec, build_model
from aermani.vehicle import arm_vehicle

SPEC = WindowSpec(**arm_vehicle().window_dims())


def _frames(b: int, seed: int = 0) -> torch.Tensor:
    return torch.randn(b, SPEC.history + 1, SPEC.frame_dim, generator=torch.Generator().manual_seed(seed))


# -- gpt2 -----------------------------------------------------------------------------------
@pytest.mark.parametrize("attn, per", [("sdpa", 1), ("eager", 1), ("sdpa", 4)])
def test_gpt2_lean_engine_computes_gpt2model(attn, per):
    torch.manual_seed(0)
    kw = dict(n_layer=2, n_embd=32, n_head=4, attn_implementation=attn, frames_per_token=per)
    ref = build_model("gpt2", SPEC, engine="transformers", **kw)
    lean = build_model("gpt2", SPEC, engine="lean", **kw)
    lean.load_state_dict(ref.state_dict())
    frames, H = _frames(6), torch.randn(6, SPEC.horizon, SPEC.h_dim)
    grads = []
    for m in (ref, lean):
        loss = m.loss(frames, H)["loss"]
        grads.append((loss, torch.autograd.grad(loss, list(m.parameters()), allow_unused=True)))
    torch.testing.assert_close(grads[0][0], grads[1][0], rtol=1e-6, atol=1e-7)
    for a, b in zip(grads[0][1], grads[1][1]):
        assert (a is None) == (b is None)  # wte: unused by both
        if a is not None:
            torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)
    ref.eval(), lean.eval()
    with torch.no_grad():
        torch.testing.assert_close(ref.predict(frames), lean.predict(frames), rtol=1e-4, atol=1e-5)
        full = ref.hidden(frames, H[:, :-1])
        torch.testing.assert_close(lean.hidden(frames, H[:, :-1], outputs_from=2), full[:, 2:], rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("engine", ["lean", "transformers"])
def test_gpt2_predict_first_is_predicts_first_step(engine):
    torch.manual_seed(0)
    model = build_model("gpt2", SPEC, n_layer=2, n_embd=32, n_head=2, engine=engine).eval()
    frames = _frames(5)
    with torch.no_grad():
        first, full = model.predict_first(frames), model.predict(frames)
    assert first.shape == (5, SPEC.h_dim)
    torch.testing.assert_close(first, full[:, 0], rtol=1e-5, atol=1e-6)


def test_gpt2_refuses_an_unknown_engine():
    with pytest.raises(ValueError, match="engine='fast' not allowed"):
        build_model("gpt2", SPEC, engine="fast")


def test_gpt2_tokens_group_the_window_right_aligned_first_group_zero_padded():
    torch.manual_seed(0)
    model = build_model("gpt2", SPEC, n_layer=1, n_embd=16, n_head=2, frames_per_token=4)
    frames = _frames(3)  # L+1 = 11 frames: groups [pad, f0, f1, f2], [f3..f6], [f7..f10]
    with torch.no_grad():
        tok = model.tokens(frames, None)
        first = torch.cat([torch.zeros(3, 1, SPEC.frame_dim), frames[:, :3]], 1)
        want = [model.frame_embed(g.reshape(3, -1)) for g in (first, frames[:, 3:7], frames[:, 7:])]
    assert model.history_tokens == 3 and tok.shape == (3, 3, 16)
    torch.testing.assert_close(tok, torch.stack(want, 1))
    assert model.transformer.config.n_positions == 3 + SPEC.horizon - 1  # the tokens it can be given, no more


@pytest.mark.parametrize("per", [1, 4, SPEC.history + 1])
def test_gpt2_with_frame_groups_is_causal_and_predicts_autoregressively(per):
    torch.manual_seed(0)
    model = build_model("gpt2", SPEC, n_layer=2, n_embd=32, n_head=2, frames_per_token=per).double().eval()
    frames = _frames(4).double()
    j = 5  # a frame of history token (j + pad) // per
    token = (j + model.history_tokens * per - (SPEC.history + 1)) // per
    changed = frames.clone()
    changed[:, j] += 3.0
    with torch.no_grad():
        a, b = model.hidden(frames), model.hidden(changed)
        pred = model.predict(frames)
        forced, first = model._teacher_forced(frames, pred), model.predict_first(frames)
    torch.testing.assert_close(a[:, :token], b[:, :token])
    assert not torch.allclose(a[:, token:], b[:, token:])
    torch.testing.assert_close(pred, forced, atol=1e-12, rtol=1e-12)  # an identity of the algorithm: float64
    torch.testing.assert_close(first, pred[:, 0], atol=1e-12, rtol=1e-12)


def test_gpt2_with_frame_groups_is_deterministic_by_seed():
    frames, H = _frames(8), torch.randn(8, SPEC.horizon, SPEC.h_dim, generator=torch.Generator().manual_seed(1))

    def loss(seed):
        torch.manual_seed(seed)
        return build_model("gpt2", SPEC, n_layer=1, n_embd=16, n_head=2, frames_per_token=4).loss(frames, H)["loss"]

    assert torch.equal(loss(3), loss(3)) and not torch.equal(loss(3), loss(4))


@pytest.mark.parametrize("config, line", [
    ({"frames_per_token": 0}, "frames_per_token must be >= 1, got 0"),
    ({"frames_per_token": SPEC.history + 2}, f"frames_per_token={SPEC.history + 2} exceeds the window's L+1="
                                             f"{SPEC.history + 1} frames"),
    ({"train_path": "quick"}, "train_path must be one of ('reference', 'fast', 'fused'), got 'quick'"),
])
def test_gpt2_refuses_bad_frame_groups_and_train_paths_in_one_line(config, line):
    with pytest.raises(ValueError) as e:
        build_model("gpt2", SPEC, **config)
    assert str(e.value) == line


# -- gp -------------------------------------------------------------------------------------
def _gp_data(n: int = 300):
    g = torch.Generator().manual_seed(1)
    frames = torch.randn(n, SPEC.history + 1, SPEC.frame_dim, generator=g)
    x = frames[:, -1]
    h = torch.sin(x[:, : SPEC.h_dim]) + 0.05 * torch.randn(n, SPEC.h_dim, generator=g)
    return frames, h.unsqueeze(1).repeat(1, SPEC.horizon, 1)


def _fit(model, frames, H, steps: int, lr: float = 0.03):
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    model.train()
    for i in range(steps):
        idx = torch.arange(i * 64, i * 64 + 64) % frames.shape[0]
        loss = model.loss(frames[idx], H[idx])["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
    return loss.item()


def test_gp_natural_gradient_steps_q_and_the_optimizer_the_rest():
    frames, H = _gp_data()
    model = build_model("gp", SPEC, num_inducing=16, variational="natural")
    model.prepare(frames, H, num_train=frames.shape[0])
    model.loss(frames[:8], H[:8])  # q(u) initialized from the prior on the first call
    q = model.gp.whitened._variational_distribution
    before = {k: getattr(q, k).detach().clone() for k in ("natural_vec", "natural_mat")}
    lengthscale = model.gp.covar_module.base_kernel.raw_lengthscale.detach().clone()
    opt = torch.optim.Adam(model.parameters(), lr=0.01)
    loss = model.loss(frames[:64], H[:64])["loss"]
    opt.zero_grad()
    loss.backward()
    # q(u) moved during backward and left no gradient for the optimizer; the hyperparameters kept theirs
    assert q.natural_vec.grad is None and q.natural_mat.grad is None
    assert not any(torch.equal(getattr(q, k), v) for k, v in before.items())
    assert model.gp.covar_module.base_kernel.raw_lengthscale.grad is not None
    opt.step()
    assert "natural_vec" not in {id(p) for p in opt.state} and len(opt.state) > 0
    assert not torch.equal(model.gp.covar_module.base_kernel.raw_lengthscale, lengthscale)
    assert torch.isfinite(torch.tensor(_fit(model, frames, H, steps=30)))


def test_gp_natural_and_cholesky_training_both_fit():
    frames, H = _gp_data()
    mse = {}
    for variational in ("natural", "cholesky"):
        torch.manual_seed(0)
        model = build_model("gp", SPEC, num_inducing=32, variational=variational)
        model.prepare(frames, H, num_train=frames.shape[0])
        _fit(model, frames, H, steps=60)
        model.eval()
        with torch.no_grad():
            mse[variational] = torch.mean((model.predict(frames) - H) ** 2).item()
    assert max(mse.values()) < 0.25 * torch.mean(H**2).item()


@pytest.mark.parametrize("kernel", ["rbf", "matern12", "matern32", "matern52"])
def test_gp_cached_mean_is_gpytorchs_predictive_mean_and_follows_updates(kernel):
    frames, H = _gp_data()
    model = build_model("gp", SPEC, num_inducing=16, kernel=kernel)
    model.prepare(frames, H, num_train=frames.shape[0])
    _fit(model, frames, H, steps=5)
    for _ in range(2):  # after a further training step the cache is rebuilt
        model.eval()
        with torch.no_grad():
            cached, reference = model.predict(frames[:50]), model._predictive(frames[:50])[0]
            again = model.predict(frames[:50])
        assert cached.shape == (50, SPEC.horizon, SPEC.h_dim)
        torch.testing.assert_close(cached[:, 0], reference, rtol=1e-4, atol=1e-5)
        torch.testing.assert_close(model.predict_first(frames[:50]), reference, rtol=1e-4, atol=1e-5)
        assert torch.equal(again, cached)
        _fit(model, frames, H, steps=1)


def test_gp_cholesky_state_loads_into_a_natural_model():
    """A Cholesky-form state (m, L), e.g. an older artifact's, read by a natural model as the same distribution."""
    frames, H = _gp_data()
    old = build_model("gp", SPEC, num_inducing=16, variational="cholesky")
    old.prepare(frames, H, num_train=frames.shape[0])
    _fit(old, frames, H, steps=10)
    old.eval()
    new = build_model("gp", SPEC, **{**old.config, "variational": "natural"}).eval()
    new.load_state_dict(old.state_dict())
    with torch.no_grad():
        (m_old, v_old), (m_new, v_new) = old._predictive(frames[:40]), new._predictive(frames[:40])
        torch.testing.assert_close(new.predict(frames[:40]), old.predict(frames[:40]), rtol=1e-3, atol=1e-4)
    torch.testing.assert_close(m_new, m_old, rtol=1e-3, atol=1e-4)
    torch.testing.assert_close(v_new, v_old, rtol=1e-3, atol=1e-4)


def test_gp_refuses_bad_variational_options():
    with pytest.raises(ValueError, match="variational='full' not allowed"):
        build_model("gp", SPEC, variational="full")
    with pytest.raises(ValueError, match="ngd_lr must be in"):
        build_model("gp", SPEC, ngd_lr=0.0)


# -- gp: the diagonal ELBO and the closed-form q(u) ------------------------------------------
@pytest.mark.parametrize("kernel,variational", [("matern52", "cholesky"), ("rbf", "cholesky"),
                                                ("matern12", "cholesky"), ("matern32", "natural")])
def test_gp_diagonal_elbo_is_gpytorchs_elbo_with_its_gradients(kernel, variational):
    """train_path=diagonal against gpytorch's VariationalELBO (reference) from the same trained state: loss to
    float32 rounding (1e-5 relative), every gradient to 1e-3 relative of its largest entry (the triangular solve
    runs in float32 against gpytorch's float64 here, as in gpytorch's own variance-only path)."""
    frames, H = _gp_data()
    torch.manual_seed(0)
    ref = build_model("gp", SPEC, num_inducing=16, kernel=kernel, variational=variational, train_path="reference")
    ref.prepare(frames, H, num_train=4 * frames.shape[0])
    _fit(ref, frames, H, steps=8)
    diag = build_model("gp", SPEC, **{**ref.config, "train_path": "diagonal"})
    diag.load_state_dict(ref.state_dict())
    out = {}
    for name, m in (("reference", ref), ("diagonal", diag)):
        m.train()
        terms = m.loss(frames[:64], H[:64])
        params = [p for p in m.parameters() if p.requires_grad]
        out[name] = terms, torch.autograd.grad(terms["loss"], params, allow_unused=True)
    (t_ref, g_ref), (t_diag, g_diag) = out["reference"], out["diagonal"]
    torch.testing.assert_close(t_diag["loss"], t_ref["loss"], rtol=1e-5, atol=0)
    torch.testing.assert_close(t_diag["mse"], t_ref["mse"], rtol=1e-5, atol=0)
    for a, b in zip(g_ref, g_diag):
        assert (a is None) == (b is None)
        if a is not None:
            torch.testing.assert_close(b, a, rtol=0, atol=1e-3 * float(a.abs().max()) + 1e-7)


def test_gp_diagonal_training_follows_the_reference_trajectory():
    """30 Adam steps on minibatches: the two ELBOs' loss sequences agree to 1e-4 relative."""
    frames, H = _gp_data()
    losses = {}
    for path in ("reference", "diagonal"):
        torch.manual_seed(0)
        model = build_model("gp", SPEC, num_inducing=16, variational="cholesky", train_path=path)
        model.prepare(frames, H, num_train=frames.shape[0])
        losses[path] = torch.tensor([_fit(model, frames, H, steps=1) for _ in range(30)])
    torch.testing.assert_close(losses["diagonal"], losses["reference"], rtol=1e-4, atol=0)


def test_gp_optimal_q_is_the_elbos_optimum():
    """After a refresh from the whole data (refresh_every=1, one full batch, num_data its size) the ELBO's gradient
    by q(u) is zero to float32 rounding, and moving q(u) either way lowers the ELBO."""
    frames, H = _gp_data(200)
    torch.manual_seed(0)
    model = build_model("gp", SPEC, num_inducing=16, variational="optimal", refresh_every=1, refresh_batches=1)
    model.prepare(frames, H, num_train=frames.shape[0])
    _fit(model, frames, H, steps=3)  # hyperparameters away from their start; each loss refreshes q(u) first
    model.train()
    model.loss(frames, H)  # q(u) refreshed for these hyperparameters and this data
    probe = build_model("gp", SPEC, **{**model.config, "variational": "cholesky"})
    probe.load_state_dict(model.state_dict())
    q = probe.gp.whitened._variational_distribution
    loss = probe.loss(frames, H)["loss"]
    g_m, g_c = torch.autograd.grad(loss, [q.variational_mean, q.chol_variational_covar])
    start = build_model("gp", SPEC, **probe.config)  # q(u) at gpytorch's initialization, same hyperparameters
    start.load_state_dict({k: v for k, v in probe.state_dict().items() if "_variational_distribution" not in k},
                          strict=False)
    start.gp.whitened.variational_params_initialized.fill_(0)
    q0 = start.gp.whitened._variational_distribution
    g0 = torch.autograd.grad(start.loss(frames, H)["loss"], [q0.variational_mean])[0]
    assert float(g_m.abs().max()) < 1e-3 * float(g0.abs().max())
    assert float(g_c.tril().abs().max()) < 1e-3 * float(g0.abs().max())
    with torch.no_grad():
        for step in (1e-2, -1e-2):
            q.variational_mean.add_(step)
            assert probe.loss(frames, H)["loss"] > loss
            q.variational_mean.sub_(step)


def test_gp_optimal_refreshes_by_its_rule_and_the_optimizer_leaves_q_alone():
    """refresh_every=4: q(u) changes after batches 1, 2, 4 and 8 of 9, never by the optimizer (no gradient)."""
    frames, H = _gp_data()
    torch.manual_seed(0)
    model = build_model("gp", SPEC, num_inducing=16, variational="optimal", refresh_every=4, refresh_batches=4)
    model.prepare(frames, H, num_train=frames.shape[0])
    q = model.gp.whitened._variational_distribution
    changed, before = [], q.variational_mean.detach().clone()
    for step in range(1, 10):
        _fit(model, frames[step * 32:], H[step * 32:], steps=1)
        assert q.variational_mean.grad is None and q.chol_variational_covar.grad is None
        changed.append(step) if not torch.equal(q.variational_mean, before) else None
        before = q.variational_mean.detach().clone()
    assert changed == [1, 2, 4, 8]


def test_gp_optimal_training_is_deterministic_by_seed_and_fits():
    frames, H = _gp_data()
    states, mse = [], []
    for _ in range(2):
        torch.manual_seed(0)
        model = build_model("gp", SPEC, num_inducing=32, variational="optimal", refresh_every=5)
        model.prepare(frames, H, num_train=frames.shape[0])
        _fit(model, frames, H, steps=20)
        model.eval()
        states.append(model.state_dict())
        with torch.no_grad():
            mse.append(torch.mean((model.predict(frames) - H) ** 2).item())
    for k in states[0]:
        assert torch.equal(states[0][k], states[1][k]), k
    assert mse[0] < 0.25 * torch.mean(H**2).item()


def test_gp_refuses_bad_train_path_and_refresh_every():
    with pytest.raises(ValueError, match="train_path='gpytorch' not allowed"):
        build_model("gp", SPEC, train_path="gpytorch")
    with pytest.raises(ValueError, match="refresh_every and refresh_batches must be >= 1, got 0, 200"):
        build_model("gp", SPEC, refresh_every=0)
