"""experiments/feedback_path.py: the model's slope dH/dtau_{t-1} and the vehicle's I - Mbar M^-1."""

import importlib

import numpy as np
import pytest
import torch

from aermani.vehicle import arm_vehicle
ARM = arm_vehicle()


def _fp():
    return importlib.import_module("experiments.feedback_path")


def test_vehicle_mass_matrix_at_hover():
    pytest.importorskip("pybullet")
    fp = _fp()
    from aermani.sim.params import SimParams

    p = SimParams()
    chi = np.array([0.3, -0.2, 1.5, 0.0, 0.0, 0.4, 0.0, np.pi / 2])
    loaded, empty = fp.VehicleMass(p, payload_kg=0.1), fp.VehicleMass(p)
    try:
        M, M0 = loaded(chi), empty(chi)
    finally:
        loaded.close()
        empty.close()
    assert np.allclose(M, M.T, atol=1e-9) and np.all(np.linalg.eigvalsh(M) > 0)
    # yawed base: the world-frame translational block is still m I (the body-to-world map is applied)
    assert np.allclose(M0[:3, :3], p.nominal_total_mass * np.eye(3), atol=1e-9)
    assert np.allclose(np.diag(M)[:3], p.nominal_total_mass + 0.1)  # the payload adds its mass to each axis
    S = np.eye(8) - np.diag(ARM.mbar_array) @ np.linalg.inv(M)
    # the arm couples z with pitch, so the vehicle is lighter than m along z alone: S_zz <= 1 - Mbar_z / m
    assert 0 < S[2, 2] <= 1 - ARM.mbar_array[2] / (p.nominal_total_mass + 0.1) + 1e-9
    assert np.abs(M[2, 3:]).max() > 1e-3


def test_model_slope_recovers_a_fitted_linear_system(tmp_path):
    """A linear model fitted on windows where H_t = A tau_{t-1} + noise-free rest: the diagnosis reads A back."""
    fp = _fp()
    from aermani.data.normalization import Normalizer
    from aermani.models.base import WindowSpec, build_model
    from aermani.runtime.artifact import save_artifact
    from aermani.runtime.batch import BatchPredictor

    spec = WindowSpec(history=3, horizon=2, **ARM.window_dims())
    rng = np.random.default_rng(0)
    frames = rng.normal(0.0, 2.0, size=(400, 4, 24))
    A = rng.normal(size=(8, 8))
    H = np.repeat((frames[:, -1, 16:] @ A.T + 0.5 * frames[:, -1, :1])[:, None], 2, axis=1)
    norm = Normalizer(frames.reshape(-1, 24).mean(0), frames.reshape(-1, 24).std(0),
                      H.reshape(-1, 8).mean(0), H.reshape(-1, 8).std(0))
    model = build_model("linear", spec)
    model.prepare(norm.normalize_frames(torch.as_tensor(frames, dtype=torch.float32)),
                  norm.normalize_h(torch.as_tensor(H, dtype=torch.float32)), len(frames))
    path = save_artifact(tmp_path / "predictor", model, norm, spec, {"trained_steps": 0})
    J = fp.model_slope(BatchPredictor(path), frames[:16])
    np.testing.assert_allclose(J, np.broadcast_to(A, J.shape), atol=2e-3 * np.abs(A).max())
    rep = fp.slope_report(J, np.broadcast_to(A, J.shape))
    assert rep["rel_dist"] < 1e-3 and np.allclose(rep["model_diag"], np.diag(A), atol=1e-2)


def test_an_affine_model_s_slope_is_its_fitted_B_in_physical_units(tmp_path):
    """An affine ridge fitted on H_t = C tau_t + rest reports B = C itself (physical), not a finite difference."""
    fp = _fp()
    from aermani.data.normalization import Normalizer
    from aermani.models.base import WindowSpec, build_model
    from aermani.runtime.artifact import save_artifact
    from aermani.runtime.batch import BatchPredictor

    spec = WindowSpec(history=3, horizon=1, **ARM.window_dims())
    rng = np.random.default_rng(1)
    frames = rng.normal(0.0, 2.0, size=(600, 4, 24))
    tau = frames[:, -1, 16:] + rng.normal(0.0, 1.0, size=(600, 8))  # tau_t near tau_(t-1), as under a PID
    C = np.diag([0.3, 0.3, 0.34, 0.8, 0.5, 0.8, -1.9, -1.4])
    H = (tau @ C.T + 0.5 * frames[:, -1, :1])[:, None]
    norm = Normalizer(frames.reshape(-1, 24).mean(0), frames.reshape(-1, 24).std(0), H[:, 0].mean(0), H[:, 0].std(0))
    model = build_model("linear", spec, residual="affine", alpha=0.0)
    model.prepare(norm.normalize_frames(torch.as_tensor(frames, dtype=torch.float32)),
                  norm.normalize_h(torch.as_tensor(H, dtype=torch.float32)), len(frames),
                  tau=norm.normalize_commands(torch.as_tensor(tau[:, None], dtype=torch.float32)))
    path = save_artifact(tmp_path / "predictor", model, norm, spec, {"trained_steps": 0})
    J = fp.learned_slope(BatchPredictor(path), frames[:8])
    np.testing.assert_allclose(J, np.broadcast_to(C, J.shape), atol=1e-3)
    assert fp.slope_report(J, np.broadcast_to(C, J.shape))["rel_dist"] < 1e-3
