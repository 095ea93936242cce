"""The control-affine residual (model.config.residual=affine): H_hat = a(window) + B(window) tau_t.

What is checked: the option's shapes on linear (frame, window) and MLP; the ridge recovers a known constant slope in
closed form; the artifact round trip (save, load, predict) and the export's refusal; the physical (a, B) that the
batch and online predictors hand out against the normalized model; the controller's closed-form command against a
direct numpy solve and against the plain law; the ill-conditioned fallback and its count; the open loop scored at the
logged commands; a bad value refused in one line; the plain default unchanged (no new weights, the same prediction
through the new keyword)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from aermani.control.affine_command import solve_command
from aermani.control.asmc import AdaptiveSlidingModeController
from aermani.data.normalization import Normalizer
from aermani.data.windows import gather_tau
from aermani.eval.open_loop import run_open_loop
from aermani.models.affine import physical
from aermani.models.base import WindowSpec, build_config, build_model
from aermani.runtime.artifact import load_artifact, save_artifact
from aermani.runtime.batch import BatchPredictor
from aermani.runtime.export import export_artifact
from aermani.runtime.online import OnlinePredictor
from aermani.vehicle import arm_vehicle

ARM = arm_vehicle()
SPEC = WindowSpec(history=3, horizon=2, **ARM.window_dims())
D = SPEC.h_dim
AFFINE = {"linear_frame": ("linear", {"residual": "affine"}),
          "linear_window": ("linear", {"residual": "affine", "inputs": "window"}),
          "mlp": ("mlp", {"residual": "affine", "hidden": [16, 16]})}


def _norm(seed: int = 0) -> Normalizer:
    g = torch.Generator().manual_seed(seed)
    return Normalizer(torch.randn(SPEC.frame_dim, generator=g), 0.5 + torch.rand(SPEC.frame_dim, generator=g),
                      torch.randn(D, generator=g), 0.5 + torch.rand(D, generator=g))


def _fitted(key: str, n: int = 400):
    """An affine model whose weights are not at initialization (the ridge fitted on random windows)."""
    name, cfg = AFFINE[key]
    torch.manual_seed(0)
    m = build_model(name, SPEC, **cfg)
    if not m.trainable:
        g = torch.Generator().manual_seed(1)
        f, tau = torch.randn(n, SPEC.history + 1, SPEC.frame_dim, generator=g), torch.randn(n, 2, D, generator=g)
        m.prepare(f, torch.randn(n, 2, D, generator=g) + tau.flip(-1), n, tau=tau)
    return m.eval()


@pytest.mark.parametrize("key", sorted(AFFINE))
def test_affine_terms_have_their_shapes_and_predict_is_a_plus_B_tau(key):
    m = _fitted(key)
    f, tau = torch.randn(5, SPEC.history + 1, SPEC.frame_dim), torch.randn(5, SPEC.horizon, D)
    a, B = m.affine_terms(f)
    assert a.shape == (5, SPEC.horizon, D) and B.shape == (5, SPEC.horizon, D, D) and m.affine
    expected = a + torch.einsum("bsij,bsj->bsi", B, tau)
    torch.testing.assert_close(m.predict(f, tau=tau), expected)
    assert float((m.predict(f, tau=tau) - m.predict(f, tau=tau + 1)).abs().max()) > 0  # tau_t matters
    with pytest.raises(ValueError, match="needs tau_t"):
        m.predict(f)
    with pytest.raises(ValueError, match=r"tau must have shape \(5, 2, 8\)"):
        m.predict(f, tau=tau[:, :1])


def test_the_affine_ridge_recovers_a_constant_slope_in_closed_form():
    g = torch.Generator().manual_seed(3)
    n = 2000
    f, tau = torch.randn(n, SPEC.history + 1, SPEC.frame_dim, generator=g), torch.randn(n, 2, D, generator=g)
    C = torch.randn(2, D, D, generator=g)
    W = torch.randn(SPEC.frame_dim, D, generator=g)
    H = (f[:, -1] @ W).unsqueeze(1) + torch.einsum("sij,bsj->bsi", C, tau) + 0.5
    m = build_model("linear", SPEC, residual="affine", alpha=0.0)
    m.prepare(f, H, n, tau=tau)
    torch.testing.assert_close(m.slope, C, atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(m.predict(f, tau=tau), H, atol=1e-4, rtol=1e-4)


def test_plain_default_keeps_its_weights_and_predicts_as_before():
    assert build_config("linear").residual == "plain" and build_config("mlp").residual == "plain"
    lin = build_model("linear", SPEC)
    assert "slope" not in lin.state_dict() and not lin.affine
    torch.manual_seed(0)
    mlp_plain = build_model("mlp", SPEC, hidden=[16, 16]).eval()
    f = torch.randn(4, SPEC.history + 1, SPEC.frame_dim)
    assert mlp_plain.net[-1].linear.out_features == SPEC.horizon * D
    torch.testing.assert_close(mlp_plain.predict(f), mlp_plain.net(f[:, -1]).view(4, SPEC.horizon, D), rtol=0, atol=0)


def test_a_bad_residual_is_refused_in_one_line_and_other_models_have_no_such_option():
    for name in ("linear", "mlp"):
        with pytest.raises(ValueError) as e:
            build_config(name, residual="bilinear")
        assert "\n" not in str(e.value) and "'bilinear'" in str(e.value) and "('plain', 'affine')" in str(e.value)
    with pytest.raises(ValueError, match="residual"):
        build_config("gp", residual="affine")


@pytest.mark.parametrize("key", sorted(AFFINE))
def test_the_artifact_round_trip_keeps_the_affine_model_and_the_export_refuses_it(key, tmp_path):
    m, norm = _fitted(key), _norm()
    path = save_artifact(tmp_path / "predictor", m, norm, SPEC, {"trained_steps": 1, "prepared": True})
    art = load_artifact(path)
    assert art.model.affine and art.model.config["residual"] == "affine"
    f, tau = torch.randn(6, SPEC.history + 1, SPEC.frame_dim), torch.randn(6, SPEC.horizon, D)
    torch.testing.assert_close(art.model.predict(f, tau=tau), m.predict(f, tau=tau), rtol=0, atol=0)
    with pytest.raises(ValueError, match="control-affine.*not exported"):
        export_artifact(art, tmp_path / "m.pt")
    assert not (tmp_path / "m.pt").exists()


def test_physical_terms_give_the_normalized_model_s_prediction():
    m, norm = _fitted("mlp"), _norm(2)
    f_phys = torch.randn(7, SPEC.history + 1, SPEC.frame_dim, dtype=torch.float64).float()
    tau_phys = 3 * torch.randn(7, SPEC.horizon, D)
    H_n = m.predict(norm.normalize_frames(f_phys), tau=norm.normalize_commands(tau_phys))
    a, B = physical(*(x[:, 0] for x in m.affine_terms(norm.normalize_frames(f_phys))), norm)
    torch.testing.assert_close(a + (B @ tau_phys[:, 0, :, None])[..., 0], norm.denormalize_h(H_n[:, 0]),
                               atol=1e-4, rtol=1e-4)


def test_batch_and_online_predictors_hand_out_the_same_physical_terms(tmp_path):
    m, norm = _fitted("linear_window"), _norm(4)
    path = save_artifact(tmp_path / "predictor", m, norm, SPEC, {"trained_steps": 1, "prepared": True})
    rng = np.random.default_rng(0)
    frames = rng.normal(size=(3, SPEC.history + 1, SPEC.frame_dim)) * norm.frame_std.numpy() + norm.frame_mean.numpy()
    tau = rng.normal(size=(3, SPEC.horizon, D))
    batch = BatchPredictor(path)
    a, B = batch.affine_terms(frames)
    np.testing.assert_allclose(batch.predict_batch(frames, tau), a + np.einsum("nij,nj->ni", B, tau[:, 0]),
                               rtol=1e-4, atol=1e-4)
    with pytest.raises(ValueError, match="logged commands"):
        batch.predict_batch(frames)
    online = OnlinePredictor(path, clip_frames_std=None)
    assert online.affine
    for frame in frames[-1]:
        online.push(frame[:D], frame[D:2 * D], frame[2 * D:3 * D])
    a1, B1 = online.estimate_affine()
    np.testing.assert_allclose(a1, a[-1], rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(B1, B[-1], rtol=1e-4, atol=1e-4)
    with pytest.raises(ValueError, match="estimate_affine"):
        online.estimate()
    with pytest.raises(ValueError, match="clip_h_std"):
        OnlinePredictor(path, clip_h_std=2.0)


def test_the_open_loop_scores_an_affine_model_at_the_logged_commands(tmp_path):
    m, norm = _fitted("linear_frame"), _norm(5)
    path = save_artifact(tmp_path / "predictor", m, norm, SPEC, {"trained_steps": 1, "prepared": True})
    batch = BatchPredictor(path, chunk=2)  # several chunks: tau follows its windows
    rng = np.random.default_rng(1)
    frames = rng.normal(size=(9, SPEC.history + 1, SPEC.frame_dim))
    tau = rng.normal(size=(9, SPEC.horizon, D))
    H = batch.predict_batch(frames, tau)
    out = run_open_loop(batch, frames, H, norm.h_std.numpy(), batch_size=4, tau=tau)
    assert out["open_loop/rmse_norm"] < 1e-6
    off = run_open_loop(batch, frames, H, norm.h_std.numpy(), batch_size=4, tau=tau + 1.0)
    assert off["open_loop/rmse_norm"] > 1e-3


def test_gather_tau_takes_the_commands_from_t_on():
    arrays = {"tau": np.arange(40.0).reshape(10, 4)}
    got = gather_tau(arrays, np.array([2, 5]), 3)
    np.testing.assert_array_equal(got[:, :, 0], [[8, 12, 16], [20, 24, 28]])


def test_the_closed_form_command_is_the_direct_solve_and_refuses_an_ill_conditioned_one():
    rng = np.random.default_rng(0)
    v, a, B = rng.normal(size=8), rng.normal(size=8), 0.3 * rng.normal(size=(8, 8))
    tau = solve_command(v, a, B, 1e3)
    np.testing.assert_allclose(tau, np.linalg.solve(np.eye(8) - B, v + a), rtol=1e-12)
    np.testing.assert_allclose(tau, v + a + B @ tau, rtol=1e-10, atol=1e-12)  # tau = v + H_hat(tau)
    near_one = np.eye(8)
    near_one[2, 2] = 1 - 1e-6  # I - B almost singular
    assert solve_command(v, a, near_one, 1e3) is None
    assert solve_command(v, a, np.full((8, 8), np.nan), 1e3) is None


def _state():
    chi = np.array([0.1, -0.2, 1.4, 0.02, -0.01, 0.05, 0.1, 1.5])
    chi_dot = np.array([0.0, 0.1, 0.0, 0.1, 0, 0, 0.2, 0])
    chi_d = np.array([0, 0, 1.5, 0, 0, 0, 0, 1.57])
    return chi, chi_dot, chi_d, np.zeros(8), np.zeros(8)


def test_the_asmc_solves_the_affine_command_against_the_plain_law():
    rng = np.random.default_rng(2)
    a, B = np.array([0, 0, 29.43, 0, 0, 0, 0.1, 0]), 0.2 * rng.normal(size=(8, 8))
    plain, affine = AdaptiveSlidingModeController(), AdaptiveSlidingModeController()
    # the first step's tau_(t-1) is 0: both take the tilt from the same force, so plain's tau is v + a
    v_plus_a = plain.command(*_state(), h_hat=a)
    tau = affine.command(*_state(), h_hat=a, h_slope=B)
    np.testing.assert_allclose((np.eye(8) - B) @ tau, v_plus_a, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(affine.last_h_hat, a + B @ tau, rtol=1e-10, atol=1e-10)
    assert (affine.affine_steps, affine.affine_fallbacks) == (1, 0) and plain.affine_steps == 0
    np.testing.assert_allclose(affine.sigma_hat, plain.sigma_hat)
    zero = AdaptiveSlidingModeController()
    np.testing.assert_array_equal(zero.command(*_state(), h_hat=a, h_slope=np.zeros((8, 8))), v_plus_a)
    with pytest.raises(ValueError, match=r"h_slope must have shape \(8, 8\)"):
        zero.command(*_state(), h_hat=a, h_slope=np.zeros((6, 6)))


def test_the_asmc_falls_back_to_h_hat_at_the_previous_command_where_i_minus_b_is_ill_conditioned():
    ctrl, ref = AdaptiveSlidingModeController({"affine_cond_max": 50.0}), AdaptiveSlidingModeController()
    a = np.array([0, 0, 29.43, 0, 0, 0, 0, 0])
    first = ctrl.command(*_state(), h_hat=a, h_slope=np.zeros((8, 8)))
    ref.command(*_state(), h_hat=a)
    B = np.eye(8) * 0.999  # cond(I - B) = 1 is fine ...
    B[0, 0] = 1.0  # ... until one row's slope is 1: I - B singular
    tau = ctrl.command(*_state(), h_hat=a, h_slope=B)
    h_prev = a + B @ first  # the plain H_hat at tau_(t-1)
    np.testing.assert_allclose(tau, ref.command(*_state(), h_hat=h_prev), rtol=1e-12, atol=1e-12)
    assert (ctrl.affine_steps, ctrl.affine_fallbacks) == (2, 1)
    np.testing.assert_allclose(ctrl.last_h_hat, h_prev, rtol=1e-12, atol=1e-9)
    with pytest.raises(ValueError, match="affine_cond_max"):
        AdaptiveSlidingModeController({"affine_cond_max": 0.0})
