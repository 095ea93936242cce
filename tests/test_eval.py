import json

import numpy as np
import pytest

from aermani.eval.closed_loop import ClosedLoopConfig, run_trial, summarize, validate
from aermani.eval.metrics import coverage, crps_samples, rmse, write_metrics_json
from aermani.eval.open_loop import OraclePredictor, ZeroBatchPredictor, run_open_loop
from aermani.sim.params import SimParams


def _windows(n=300, seed=0):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, 11, 24)), rng.normal(2.0, 3.0, size=(n, 8, 8))


def test_open_loop_oracle_zero_and_norm():
    frames, H = _windows()
    std = np.full(8, 2.0)
    m = run_open_loop(OraclePredictor(H), frames, H, std, batch_size=64)
    assert m["open_loop/rmse_norm"] == pytest.approx(0.0, abs=1e-12)
    z = run_open_loop(ZeroBatchPredictor(), frames, H, std, batch_size=64)
    rms = np.sqrt(np.mean(H[:, 0] ** 2, axis=0))
    for i in range(8):
        assert z[f"open_loop/rmse/H{i + 1}"] == pytest.approx(rms[i])
        assert z[f"open_loop/rmse_norm/H{i + 1}"] == pytest.approx(rms[i] / 2.0)
    assert "open_loop/crps" not in z


def test_crps_coverage_probabilistic():
    frames, H = _windows(200)
    y = H[:, 0]

    class Gauss:
        probabilistic = True

        def predict_batch(self, f):
            return np.zeros((len(f), 8))

        def sample_batch(self, f, n):
            return np.random.default_rng(len(f)).normal(0, 1, size=(n, len(f), 8))

    m = run_open_loop(Gauss(), frames, H, np.ones(8), n_samples=400, batch_size=50)
    assert 0 < m["open_loop/crps"] and 0 <= m["open_loop/coverage90"] <= 1
    # a point mass at the truth scores CRPS 0 and covers everything
    s = np.repeat(y[None], 5, axis=0)
    assert np.allclose(crps_samples(s, y), 0) and np.allclose(coverage(s, y), 1)
    # CRPS of N(0,1) samples at y=0 -> (sqrt2 - 1)/sqrt(pi) ~ 0.2337
    s = np.random.default_rng(1).normal(size=(4000, 1, 1))
    assert crps_samples(s, np.zeros((1, 1)))[0] == pytest.approx(0.2337, abs=0.01)
    assert rmse([1.0, 3.0], [1.0, 1.0]) == pytest.approx(np.sqrt(2))


def test_metrics_json_atomic_merge_and_nan(tmp_path):
    p = write_metrics_json(tmp_path / "metrics.json", {"a": 1.0, "b": float("nan")})
    write_metrics_json(p, {"c": np.float32(2.0)})
    d = json.loads(p.read_text())
    assert d == {"a": 1.0, "b": None, "c": 2.0}


def test_bad_cell_and_mission_fail_before_flying():
    with pytest.raises(ValueError, match="payloads_g"):
        validate(ClosedLoopConfig.from_dict({"payloads_g": [900]}))
    with pytest.raises(ValueError, match="mission.name"):
        validate(ClosedLoopConfig.from_dict({"mission": {"name": "juggle"}}))
    with pytest.raises(ValueError, match="unknown closed_loop keys"):
        ClosedLoopConfig.from_dict({"cells": 3})
    with pytest.raises(ValueError, match="speeds"):
        ClosedLoopConfig.from_dict({"speeds": [0.0]})
    # a reference beyond the controller's tilt limit (here 9.4 m/s^2 > g tan 35 deg) is refused, not flown
    with pytest.raises(ValueError, match=r"speed 1.0 m/s asks 9.4 m/s\^2"):
        validate(ClosedLoopConfig.from_dict({"speeds": [0.5, 1.0], "mission": {"ramp_fraction": 0.4}}))


class FakeSim:
    """Point-mass stand-in: integrates the commanded force; 'mode' forces one failure."""

    def __init__(self, params, seed, mode=None):
        self.dt, self.mode, self.k = params.dt, mode, 0
        self.payload_attached = False

    def reset(self, chi0, chi_dot0=None):
        self.chi, self.chi_dot = np.array(chi0, float), np.zeros(8)

    def set_command(self, tau):
        self.tau = np.asarray(tau, float)

    def step(self, n=1):
        self.k += 1
        acc = np.zeros(8)
        acc[:3] = self.tau[:3] / 3.0 - np.array([0, 0, 9.81])
        self.chi_dot += acc * self.dt
        self.chi += self.chi_dot * self.dt
        self.chi[2] = max(self.chi[2], 0.3)
        t = self.k * self.dt
        if t > 5.0:
            if self.mode == "nan":
                self.chi[0] = np.nan
            elif self.mode == "flip":
                self.chi[3] = 2.0
            elif self.mode == "ground":
                self.chi[2] = 0.31
            elif self.mode == "off":
                self.chi[0] = 5.0
        if not (self.mode == "flip" and t > 5.0):
            self.chi[3:6] = 0.0  # attitude held level

    def true_state(self):
        return self.chi.copy(), self.chi_dot.copy()

    measure = true_state

    def attach_payload(self, m):
        self.payload_attached = True

    def release_payload(self):
        self.payload_attached = False

    def close(self):
        pass


@pytest.mark.parametrize("mode,reason", [("nan", "nan"), ("flip", "flip"), ("ground", "ground_impact"),
                                         ("off", "off_path")])
def test_failure_detector_fires_and_is_counted(mode, reason):
    cfg = ClosedLoopConfig.from_dict({"payloads_g": [300], "speeds": [1.0], "trials": 2, "joint_hz": 50.0,
                                      "mission": {"truncate_after": "to_A"}})
    res = [run_trial(cfg, 300, 1.0, s, sim_factory=lambda p, sd: FakeSim(p, sd, mode)) for s in range(2)]
    assert all(r["failed"] and r["failure"] == reason for r in res), [(r["failure"], r["t_fail"]) for r in res]
    assert all(5.0 <= r["t_fail"] < 5.2 for r in res)
    m = summarize(res, cfg)
    assert m["closed_loop/p300_v1.0/failures"] == 2 and np.isnan(m["closed_loop/p300_v1.0/rmse_mean"])


def test_payload_attached_after_A_detached_after_B_full_mission():
    """Point-mass stand-in (attitude level), whole mission: the payload attaches once at the grasp event at A and
    detaches once at the release event at B, and the gripper state the sim saw matches."""
    from aermani.control.mission import PickPlaceMission

    seen = []

    class Probe(FakeSim):
        def attach_payload(self, m):
            seen.append(("attach", self.k * self.dt, m, self.chi[:2].copy()))
            super().attach_payload(m)

        def release_payload(self):
            seen.append(("release", self.k * self.dt, 0.0, self.chi[:2].copy()))
            super().release_payload()

    cfg = ClosedLoopConfig.from_dict({"payloads_g": [500], "speeds": [1.0], "trials": 1, "joint_hz": 50.0,
                                      "plots": False})
    r = run_trial(cfg, 500, 1.0, 0, sim_factory=lambda p, sd: Probe(p, sd))
    rest = SimParams().vehicle.gear_height
    mis = PickPlaceMission({"speed": 1.0, "start_z": rest})
    assert not r["failed"], r["failure"]
    assert [k for k, *_ in seen] == ["attach", "release"]
    assert seen[0][2] == pytest.approx(0.5)
    assert r["t_attach"] == pytest.approx(mis.t_grasp, abs=0.01)
    assert r["t_detach"] == pytest.approx(mis.t_release, abs=0.01)
    assert np.linalg.norm(seen[0][3] - mis.point_A[:2]) < 0.3 and np.linalg.norm(seen[1][3] - mis.point_B[:2]) < 0.3


@pytest.mark.slow
def test_learned_predictor_checkpoint_path_flies_and_counts(tmp_path):
    """run_closed_loop(cfg, predictor=<a run's predictor>) with an (untrained) checkpoint: no crash or hang, failures
    counted. Set AERMANI_TEST_PREDICTOR to a run's predictor to run it."""
    import os

    ckpt = os.environ.get("AERMANI_TEST_PREDICTOR")
    if not ckpt or not os.path.exists(ckpt):
        pytest.skip("AERMANI_TEST_PREDICTOR not set")
    from aermani.eval.closed_loop import run_closed_loop

    cfg = {"payloads_g": [300], "speeds": [1.0], "trials": 1, "workers": 1, "plots": False,
           "mission": {"truncate_after": "grasp"}, "failure": {"max_wall_s": 120.0}}
    m = run_closed_loop(cfg, predictor=ckpt)
    assert m["closed_loop/trials"] == 1 and m["closed_loop/failures"] in (0, 1)
    assert np.isfinite(m["closed_loop/latency_ms_p50"])


class ConstPredictor:
    """Predictor stand-in: full after `window` frames, returns a constant H holding the point mass up."""

    def __init__(self, window=11):
        self.window, self.n, self.last_latency_s = window, 0, 0.0
        self.frames = []

    def reset(self):
        self.n, self.frames = 0, []

    def push(self, chi, chi_dot, tau_prev):
        self.n += 1
        self.frames.append(np.asarray(tau_prev, float).copy())

    @property
    def ready(self):
        return self.n >= self.window

    def estimate(self):
        return np.array([0.0, 0.0, 3.0 * 9.81, 0, 0, 0, 0, 0])


@pytest.mark.parametrize("prefill", ["zero", "nominal"])
def test_prefill_hands_over_once_buffer_full_and_airborne(prefill):
    """prefill=zero (Algorithm 1): the predictor's H_hat from the first control step with a full buffer, 0 before;
    prefill=nominal: H_nom until the buffer is full AND z >= prefill_min_z, then the (2 Hz low-passed) estimate."""
    from aermani.control.nominal import NominalResidual

    cfg = ClosedLoopConfig.from_dict({"payloads_g": [300], "speeds": [1.0], "trials": 1, "joint_hz": 50.0,
                                      "attitude_hz": 50.0, "plots": False, "prefill": prefill, "prefill_min_z": 0.8,
                                      "h_filter_hz": 2.0, "mission": {"truncate_after": "to_A"}})
    r = run_trial(cfg, 300, 1.0, 0, predictor=ConstPredictor(), keep_log=True,
                  sim_factory=lambda p, sd: FakeSim(p, sd))
    log, th = r["log"], r["t_handover"]
    before, after = log["t"] < th - 1e-9, log["t"] >= th - 1e-9
    assert before.any() and after.any()
    if prefill == "zero":
        assert th == pytest.approx(0.10, abs=1e-9)  # the 11th frame (100 Hz from t=0) is pushed at the 0.10 s step
        assert np.all(log["h_hat"][before] == 0.0)
    else:
        nom = NominalResidual(SimParams())
        z = log["chi"][:, 2]
        assert z[after][0] >= 0.8 - 0.05 and np.all(z[before] < 0.8 + 0.05)  # measured = true in FakeSim
        i = int(np.flatnonzero(before)[-1])
        assert log["h_hat"][i][2] == pytest.approx(nom(log["chi"][i])[2], abs=3.0)  # gravity from H_nom
        assert log["h_hat"][i][2] > 25.0
    # After the hand-over H_hat is the low-passed estimate: starts at it and stays at it (constant input).
    np.testing.assert_allclose(log["h_hat"][after][:, 2], 3.0 * 9.81, atol=1e-9)


def test_frame_tau_mean_averages_inner_loop_commands():
    """frame_tau=mean pushes the command averaged over the physics steps of the last frame interval (what the
    training's 100 Hz ZOH command was); last pushes the one held at the frame. The 400 Hz joint loop varies it."""

    class Wobble(FakeSim):
        applied = []

        def step(self, n=1):
            self.applied.append(self.tau.copy())
            super().step(n)
            self.chi_dot[6] = 0.3 * np.sin(0.7 * self.k)  # joint-rate "noise": the joint rows change every step

    for mode in ("last", "mean"):
        cfg = ClosedLoopConfig.from_dict({"payloads_g": [300], "speeds": [1.0], "trials": 1, "joint_hz": 400.0,
                                          "attitude_hz": 50.0, "plots": False, "frame_tau": mode,
                                          "mission": {"truncate_after": "takeoff"}})
        pred, Wobble.applied = ConstPredictor(), []
        run_trial(cfg, 300, 1.0, 0, predictor=pred, sim_factory=lambda p, sd: Wobble(p, sd))
        frames, applied = np.array(pred.frames)[1:50], np.array(Wobble.applied)
        want = (np.array([applied[4 * j:4 * j + 4].mean(0) for j in range(49)]) if mode == "mean"
                else applied[3:4 * 49:4])
        np.testing.assert_allclose(frames, want, atol=1e-12)
        assert np.ptp(applied[:200, 6]) > 0.1  # the command really varies within a frame interval
    with pytest.raises(ValueError, match="frame_tau"):
        ClosedLoopConfig.from_dict({"frame_tau": "median"})
    with pytest.raises(ValueError, match="prefill"):
        ClosedLoopConfig.from_dict({"prefill": "oracle"})
