import numpy as np
import pytest

from aermani.control.asmc import AdaptiveSlidingModeController, ASMCConfig
from aermani.control.mission import PickPlaceMission, make_mission
from conftest import conf_yaml, product_closed_loop_config

DEG = np.pi / 180


def test_mission_geometry_events_and_smoothness():
    m = PickPlaceMission({"speed": 1.0, "start_z": 0.3})
    assert np.allclose(m.reference(m.t_grasp)[0][:3], [1, 1, 1.5])
    assert np.allclose(m.reference(m.t_release)[0][:3], [-1, -1, 1.5])
    assert np.allclose(m.reference(m.t_grasp)[0][6:], [50 * DEG, 50 * DEG])
    assert np.allclose(m.reference(0.0)[0][[0, 1, 2, 6, 7]], [0, 0, 0.3, 0, 90 * DEG])
    assert np.allclose(m.reference(m.duration)[0][:3], [0, 0, 0.3])
    ts = np.arange(0, m.duration, 0.002)
    R = np.array([np.concatenate(m.reference(t)) for t in ts])
    # analytic derivatives match finite differences; acceleration has no jumps (C2)
    assert np.abs(np.gradient(R[:, :8], ts, axis=0) - R[:, 8:16])[3:-3].max() < 1e-2
    assert np.abs(np.gradient(R[:, 8:16], ts, axis=0) - R[:, 16:])[3:-3].max() < 2e-2
    assert np.abs(np.diff(R[:, 16:], axis=0)).max() < 0.2  # |jerk| < 100 /s^3
    # average speed along the path segments is the requested one
    for _name, _t0, dur, kind, data in m.segments:
        if kind == "path":
            assert data[0].length / dur == pytest.approx(1.0)


def test_bad_configs_raise():
    with pytest.raises(ValueError, match="robust"):
        ASMCConfig(robust="bogus")
    with pytest.raises(ValueError, match="lam"):
        ASMCConfig(lam=[1, 2])
    with pytest.raises(ValueError, match="mission.path"):
        PickPlaceMission({"path": "spiral"})


@pytest.mark.parametrize("robust", ["paper", "per_row", "scaled"])
def test_asmc_law_matches_eq10(robust):
    c = AdaptiveSlidingModeController({"robust": robust})
    chi = np.array([0.1, -0.2, 1.4, 0, 0, 0.05, 0.1, 1.5])
    chi_dot = np.array([0.0, 0.1, 0.0, 0, 0, 0, 0, 0])
    chi_d = np.array([0, 0, 1.5, 0, 0, 0, 0, 1.57])
    H = np.array([0, 0, 29.43, 0, 0, 0, 0, 0])
    tau = c.command(chi, chi_dot, chi_d, np.zeros(8), np.zeros(8), H)
    s = c.last_s
    nominal = -c.lam * s + c.mbar * (-c.phi * (chi_dot - 0)) + H
    robust_term = nominal - tau
    if robust == "per_row":
        assert np.allclose(robust_term, c.unit * 0.1 * s / np.sqrt(s * s + 0.1))
    else:
        base = 0.1 * s / np.sqrt(s @ s + 0.1)
        assert np.allclose(robust_term, c.unit * base * (c.mbar / 2.0 if robust == "scaled" else 1.0))
    # sigma_hat_dot = |s| - nu sigma_hat, explicit Euler at 1/50 s
    norm = np.abs(s) if robust == "per_row" else np.linalg.norm(s)
    assert np.allclose(c.sigma_hat, 0.1 + 0.02 * (norm - 2.0 * 0.1))


def _sim_or_skip():
    try:
        from aermani.sim.vehicle import AerialManipulatorSim  # noqa: F401
    except Exception as exc:  # the simulator lands separately
        pytest.skip(f"simulator unavailable: {exc}")


def test_short_mission_payload_events_real_sim():
    _sim_or_skip()
    from aermani.eval.closed_loop import ClosedLoopConfig, run_trial

    cfg = ClosedLoopConfig.from_dict({"mission": {"truncate_after": "carry"}, "plots": False})
    from aermani.sim.params import SimParams

    r = run_trial(cfg, 300, 1.0, 0)
    rest = SimParams().vehicle.gear_height
    assert r["t_attach"] == pytest.approx(PickPlaceMission({"speed": 1.0, "start_z": rest}).t_grasp, abs=0.01)
    if not r["failed"]:
        assert np.isnan(r["t_detach"])  # released only at B (after carry)
    assert r["n"] > 0 and np.isfinite(r["rmse"])


def test_controller_alone_flies_to_A_with_servo_rate_arm():
    """ASMC alone (Table III, nominal prior, no payload yet) flies takeoff + transit to A within stated bounds;
    the arm rows at the servo rate hold the tucked pose (measured: RMSE 0.024 m, max 0.044 m, attitude 0.026 rad,
    joints 0.016 rad)."""
    _sim_or_skip()
    from aermani.eval.closed_loop import ClosedLoopConfig, run_trial

    cfg = ClosedLoopConfig.from_dict({"mission": {"truncate_after": "to_A"}, "plots": False,
                                      "sim": conf_yaml("sim/default.yaml"),
                                      "joint_hz": 400.0})
    r = run_trial(cfg, 300, 0.5, 0)
    assert not r["failed"], r["failure"]
    assert r["rmse"] < 0.1 and r["max_err"] < 0.15, (r["rmse"], r["max_err"])
    assert r["att_rmse"] < 0.08 and r["joint_rmse"] < 0.04, (r["att_rmse"], r["joint_rmse"])


def test_arm_rows_at_50hz_limit_cycle():
    """Documents why the arm rows run at the servo rate: at 50 Hz ZOH Table III's Lambda_alpha = 3 on the
    coupled arm (smallest free-base joint inertia ~0.012 kg m^2, dt K / J ~ 5 > 2) limit-cycles (joint RMSE ~1 rad)."""
    _sim_or_skip()
    from aermani.eval.closed_loop import ClosedLoopConfig, run_trial

    cfg = ClosedLoopConfig.from_dict({"mission": {"truncate_after": "takeoff"}, "plots": False,
                                      "sim": conf_yaml("sim/default.yaml"),
                                      "joint_hz": 50.0})
    r = run_trial(cfg, 300, 0.5, 0)
    assert r["joint_rmse"] > 0.3, r["joint_rmse"]


def test_controller_alone_carries_500g_at_1ms_within_bounds():
    """The hardest Table II cell with the product configs: ASMC alone (nominal prior without the payload), 500 g at
    1.0 m/s, the mission up to the end of the carry to B. Flies without failure, attaches the payload at the grasp,
    and stays within the stated bounds (measured, seed 0: RMSE 0.204 m, max 0.403 m, attitude 0.125 rad, joints
    0.317 rad; with the earlier 0.4 speed ramps, whose reference exceeds the tilt limit, attitude 0.58 rad)."""
    _sim_or_skip()
    from aermani.eval.closed_loop import ClosedLoopConfig, run_trial

    cfg = ClosedLoopConfig.from_dict(product_closed_loop_config(plots=False, mission={"truncate_after": "carry"}))
    r = run_trial(cfg, 500, 1.0, 0)
    assert not r["failed"], r["failure"]
    assert r["t_attach"] == pytest.approx(PickPlaceMission({"speed": 1.0, "start_z": 0.35}).t_grasp, abs=0.01)
    assert np.isnan(r["t_detach"])
    assert r["rmse"] < 0.3 and r["max_err"] < 0.6, (r["rmse"], r["max_err"])
    assert r["att_rmse"] < 0.2 and r["joint_rmse"] < 0.4, (r["att_rmse"], r["joint_rmse"])


@pytest.mark.parametrize("path", ["lemniscate", "vertical_eight", "circle"])
def test_path_families_pass_A_and_B_smoothly(path):
    m = make_mission({"path": path, "speed": 1.0, "start_z": 0.35})
    assert np.allclose(m.reference(m.t_grasp)[0][:3], [1, 1, 1.5]) and np.allclose(m.point_B, [-1, -1, 1.5])
    assert np.allclose(m.reference(0.0)[0][:2], m.reference(m.duration)[0][:2])  # lands where it took off
    ts = np.arange(0, m.duration, 0.002)
    R = np.array([np.concatenate(m.reference(t)) for t in ts])
    assert np.abs(np.gradient(R[:, :8], ts, axis=0) - R[:, 8:16])[3:-3].max() < 1e-2
    assert np.abs(np.gradient(R[:, 8:16], ts, axis=0) - R[:, 16:])[3:-3].max() < 2e-2
    carry = [(t0, dur) for name, t0, dur, *_ in m.segments if name == "carry"][0]
    z = R[(ts > carry[0]) & (ts < sum(carry)), 2]
    if path == "vertical_eight":
        assert z.min() < 1.0 and z.max() > 2.0  # the lobes leave the horizontal plane
    else:
        assert np.allclose(z, 1.5)


def test_release_along_the_path_in_motion():
    full = make_mission({"speed": 1.0, "start_z": 0.35})
    mid = make_mission({"speed": 1.0, "start_z": 0.35, "release_at": 0.5})
    assert full.duration == pytest.approx(mid.duration) and full.t_grasp == pytest.approx(mid.t_grasp)
    assert mid.phase(mid.t_release) == "carry" and full.phase(full.t_release) == "release"
    assert np.linalg.norm(mid.reference(mid.t_release)[1][:3]) > 0.9  # released while flying, not hovering
    with pytest.raises(ValueError, match="release_at"):
        make_mission({"release_at": 0.0})
    with pytest.raises(ValueError, match="mission.name"):
        make_mission({"name": "juggle"})


def test_feasibility_check_covers_other_paths():
    from aermani.eval.closed_loop import ClosedLoopConfig, validate

    validate(ClosedLoopConfig.from_dict({"speeds": [1.0], "mission": {"path": "vertical_eight"}}))
    # the vertical figure-eight at 1.2 m/s dives faster than the 35 deg tilt limit allows
    with pytest.raises(ValueError, match="vertical_eight at speed 1.2 m/s"):
        validate(ClosedLoopConfig.from_dict({"speeds": [1.2], "mission": {"path": "vertical_eight"}}))


def test_trials_differ_by_seed_and_repeat_real_sim():
    """Each trial seed draws wind, gusts, sensor noise and the initial offset (conf/eval/closed_loop.yaml)."""
    _sim_or_skip()
    from aermani.eval.closed_loop import ClosedLoopConfig, run_trial

    cfg = ClosedLoopConfig.from_dict(product_closed_loop_config(plots=False, mission={"truncate_after": "to_A"}))
    assert cfg.wind and cfg.sensor_noise
    a, b, a2 = (run_trial(cfg, 300, 1.0, s, keep_log=True) for s in (0, 1, 0))
    assert np.array_equal(a["log"]["chi"], a2["log"]["chi"]) and a["rmse"] == a2["rmse"]
    assert np.abs(a["log"]["chi"][:, :3] - b["log"]["chi"][:, :3]).max() > 0.01
    assert a["wind_speed"] != b["wind_speed"]


def _hold_against_constant_disturbance(integral: bool, seconds: float = 30.0):
    """8 decoupled double integrators M chi_ddot = tau + d held at chi_d by the ASMC at 50 Hz; returns the final
    error. d is a payload-like 3 N pull down on z plus a 0.2 N m load on joint 1."""
    c = AdaptiveSlidingModeController({"integral": integral})
    M = np.array([3.0, 3.0, 3.0, 0.04, 0.04, 0.07, 0.05, 0.05])
    d = np.zeros(8)
    d[2], d[6] = -3.0, 0.2
    chi, chi_dot, chi_d = np.zeros(8), np.zeros(8), np.zeros(8)
    chi_d[2] = 1.5
    chi[2] = 1.5
    for _ in range(int(seconds * 50)):
        tau = c.command(chi, chi_dot, chi_d, np.zeros(8), np.zeros(8))
        for _ in range(8):  # physics at 400 Hz under the held command
            chi_dot = chi_dot + (tau + d) / M / 400.0
            chi = chi + chi_dot / 400.0
    return chi - c.last_chi_d


def test_integral_action_removes_constant_disturbance_error():
    plain, integ = _hold_against_constant_disturbance(False), _hold_against_constant_disturbance(True)
    assert abs(plain[2]) > 0.05 and abs(plain[6]) > 0.02  # Lambda s = d: a steady sag
    assert abs(integ[2]) < 2e-3 and abs(integ[6]) < 2e-3
    with pytest.raises(ValueError, match="controller.ki"):
        ASMCConfig(ki=[-1.0] * 8)


def test_asmc_integral_config_extends_asmc():
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from conftest import ROOT

    with initialize_config_dir(str(ROOT / "conf"), version_base=None):
        cfg = compose("eval", overrides=["controller=asmc_integral"])
    c = ASMCConfig.from_dict(OmegaConf.to_container(cfg.controller))
    base = ASMCConfig.from_dict(conf_yaml("controller/asmc.yaml"))
    assert c.integral and not base.integral
    assert {**c.to_dict(), "integral": False} == base.to_dict()  # same gains otherwise
