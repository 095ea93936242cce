"""The parts of a closed-loop trial, each alone: timing plan, hand-over policy, recorder, failure checks, trial
conditions, progress lines."""

import re

import numpy as np
import pytest

from aermani.control.mission import make_mission
from aermani.eval.failures import FailureCheck, FailureConfig
from aermani.eval.flight_progress import FlightProgress
from aermani.eval.handover import FrameFeed, HandoverPolicy
from aermani.eval.metrics import cell_name
from aermani.eval.trial_conditions import TrialConditions, TrialWind
from aermani.eval.trial_record import TrialRecorder
from aermani.eval.trial_timing import TimingPlan
from aermani.sim.params import SimParams


def test_timing_plan_ticks_at_each_rate():
    plan = TimingPlan(400, 100, 50, 400, 200, duration_s=1.0)
    ticks = [plan.ticks(k) for k in range(plan.n_steps)]
    assert plan.n_steps == 400
    assert sum(t.data for t in ticks) == 100 and sum(t.control for t in ticks) == 50
    # inner loops fill the steps between control steps, never on one
    assert sum(t.joint for t in ticks) == 400 - 50 and sum(t.attitude for t in ticks) == 200 - 50
    assert not any(t.control and (t.joint or t.attitude) for t in ticks)
    assert all(t.measure for t in ticks if t.control)
    no_inner = TimingPlan(400, 100, 50, 50, 50, duration_s=1.0)
    assert not any(no_inner.ticks(k).command and not no_inner.ticks(k).control for k in range(400))
    with pytest.raises(ValueError, match="control_hz"):
        TimingPlan(400, 100, 30, 400, 400, duration_s=1.0)


class Stub:
    def __init__(self, ready_after=3, value=5.0):
        self.n, self.ready_after, self.value, self.last_latency_s = 0, ready_after, value, 0.001
        self.pushed = []

    @property
    def ready(self):
        return self.n >= self.ready_after

    def push(self, chi, chi_dot, tau):
        self.n += 1
        self.pushed.append(np.array(tau, float))

    def estimate(self):
        return np.full(8, self.value)


def test_handover_latches_after_buffer_and_height_then_filters():
    params = SimParams()
    pred = Stub(ready_after=1, value=10.0)
    pol = HandoverPolicy(pred, params, prefill="nominal", prefill_min_z=0.8, h_filter_hz=2.0, control_hz=50.0)
    low, high = np.zeros(8), np.zeros(8)
    low[2], high[2] = 0.5, 1.0
    pred.n = 1
    h0 = pol.h_hat(0.0, low, np.zeros(8))
    assert not pol.learned and h0[2] > 25  # H_nom holds the weight below prefill_min_z
    h1 = pol.h_hat(0.02, high, np.zeros(8))
    assert pol.learned and pol.t_handover == 0.02 and np.allclose(h1, 10.0)  # filter starts at the estimate
    pred.value = 20.0
    h2 = pol.h_hat(0.04, low, np.zeros(8))  # latched: back below the height it stays learned
    a = 1 - np.exp(-2 * np.pi * 2.0 / 50.0)
    assert pol.learned and np.allclose(h2, 10.0 + a * 10.0) and len(pol.latency_ms) == 2
    alone = HandoverPolicy(None, params)  # controller alone: the nominal prior, no hand-over
    assert alone.h_hat(0.0, low, np.zeros(8))[2] > 25 and not alone.learned


def test_frame_feed_last_or_mean_command():
    for mode, want in (("last", 3.0), ("mean", 2.0)):
        pred = Stub()
        feed = FrameFeed(pred, mode)
        for v in (1.0, 2.0, 3.0):
            feed.applied(np.full(8, v))
        feed.push(np.zeros(8), np.zeros(8), np.full(8, 3.0))
        assert np.allclose(pred.pushed[-1], want)


def test_recorder_scores_from_liftoff():
    rec = TrialRecorder()
    for t in np.arange(0, 2, 0.02):
        chi, chi_d = np.zeros(8), np.zeros(8)
        chi[0] = 0.3 if t >= 1.0 else 5.0  # a large error before lift-off must not count
        rec.record(t, chi, chi_d, np.ones(8), np.zeros(8), "ground" if t < 1 else "takeoff")
    s = rec.score(liftoff_t=1.0)
    assert s["rmse"] == pytest.approx(0.3) and s["max_err"] == pytest.approx(0.3) and s["n"] == 50
    assert s["effort_force"] == pytest.approx(np.sqrt(3))
    assert set(rec.arrays()["phase"]) == {0, 1}
    assert np.isnan(TrialRecorder().score(0.0)["rmse"])


def test_failure_checks_each_reason():
    mission = make_mission({"speed": 1.0, "start_z": 0.35})
    fc = FailureCheck(FailureConfig(max_wall_s=10.0), mission, rest_z=0.35)
    t_air = mission.t_grasp
    hover = mission.reference(t_air)[0]
    z = np.zeros(8)
    assert fc.check(hover, z, t_air) is None
    assert fc.check(np.full(8, np.nan), z, t_air) == "nan"
    flip = hover.copy()
    flip[3] = 2.0
    assert fc.check(flip, z, t_air) == "flip"
    low = hover.copy()
    low[2] = 0.36
    assert fc.check(low, z, t_air) == "ground_impact"
    assert fc.check(low, z, 0.0) is None  # on the ground before takeoff is fine
    far = hover.copy()
    far[:3] += [3.0, 0, 0]
    assert fc.check(far, z, t_air) == "off_path"
    assert fc.check(hover, z, t_air, wall_s=11.0) == "timeout"


def test_trial_conditions_differ_by_seed_and_repeat():
    wind = TrialWind()
    a, b, a2 = (TrialConditions.draw(s, 0.05, 2.0, wind) for s in (0, 1, 0))
    assert np.array_equal(a.wind_mean, a2.wind_mean) and a.gust_std == a2.gust_std
    assert not np.allclose(a.wind_mean, b.wind_mean) and not np.allclose(a.offset_xy, b.offset_xy)
    speeds = [np.linalg.norm(TrialConditions.draw(s, 0.05, 2.0, wind).wind_mean) for s in range(200)]
    assert max(speeds) <= 1.0 and np.mean(speeds) == pytest.approx(0.5, abs=0.08)
    still = TrialConditions.draw(0, 0.05, 2.0, None)  # no wind: the other draws are the same
    assert np.array_equal(still.offset_xy, a.offset_xy) and not still.wind_mean.any() and still.gust_std is None


def test_a_trial_flies_the_sim_config_with_its_drawn_wind():
    from aermani.eval.closed_loop import ClosedLoopConfig, trial_sim_params

    cfg = ClosedLoopConfig.from_dict({"sim": {"aero": {"wind_mean": [1.0, 0.0, 0.5], "drag_linear": [1, 1, 1]}}})
    cond = TrialConditions.draw(0, 0.05, 2.0, cfg.wind)
    p = trial_sim_params(cfg, cond)
    assert p.effects.wind and p.aero.gust_std == cond.gust_std and p.aero.drag_linear == (1.0, 1.0, 1.0)
    assert np.allclose(p.aero.wind_mean, cond.wind_mean + [1.0, 0.0, 0.5])
    calm = ClosedLoopConfig.from_dict({"wind": None})
    assert not trial_sim_params(calm, TrialConditions.draw(0, 0.05, 2.0, None)).effects.wind


@pytest.mark.parametrize("sim,rule", [({"aero": {"gust_std": 0.3}}, "eval.wind.gust_std_ms"),
                                      ({"effects": {"wind": True}}, "eval.wind"),
                                      ({"physics_hz": 800.0}, "eval.physics_hz"),
                                      ({"effects": {"sensor_noise": False}}, "eval.sensor_noise")])
def test_sim_settings_a_trial_would_replace_are_refused(sim, rule):
    from aermani.eval.closed_loop import ClosedLoopConfig, check_sim_config

    with pytest.raises(ValueError, match=f"not used by a closed-loop trial, which takes {re.escape(rule)}"):
        check_sim_config(ClosedLoopConfig.from_dict({"sim": sim}))
    check_sim_config(ClosedLoopConfig.from_dict({"sim": {"aero": {"gust_std": 0.3}}, "wind": None}))


def test_cell_names_keep_the_full_speed():
    assert cell_name(300, 0.75) == "p300_v0.75" and cell_name(300, 0.8) == "p300_v0.8"
    assert cell_name(300, 1.0) == "p300_v1.0" and cell_name(500.0, 0.5) == "p500_v0.5"


def test_progress_prints_one_line_per_finished_cell(capsys):
    def res(p, v, e, failure=""):
        return {"payload_g": p, "speed": v, "rmse": e, "failed": bool(failure), "failure": failure,
                "t_fail": 12.34 if failure else float("nan"), "wall_s": 1.0, "flown_s": 12.34 if failure else 25.0}

    with FlightProgress([300, 500], [0.5, 1.0], 2, "ASMC") as bar:
        bar.done(res(300, 0.5, 0.1))
        bar.done(res(300, 0.5, 0.3))
        bar.done(res(300, 1.0, 0.2))
        bar.done(res(500, 0.5, 0.2))
        bar.done(res(500, 0.5, 9.9, failure="ground_impact"))
        bar.done(res(500, 1.0, 9.9, failure="tilt"))
        bar.done(res(500, 1.0, 9.9, failure="ground_impact"))
    lines = capsys.readouterr().err.splitlines()
    assert ("p300_v0.5: 2 flights, position RMSE 0.200 ± 0.100 m (mean ± std of 2 flown through), none failed, "
            "25.0 s simulated each, 2 s wall") in lines
    # one trial through: its score alone, no "± 0.000"; the failure's reason and time in the line
    assert ("p500_v0.5: 2 flights, position RMSE 0.200 m, 1 failed (ground_impact at 12.3 s), 12.3-25.0 s "
            "simulated, 2 s wall") in lines
    assert any(x.startswith("p500_v1.0: 2 flights, position RMSE n/a") and "tilt at 12.3 s, ground_impact" in x
               for x in lines)
    assert not any(x.startswith("p300_v1.0:") for x in lines)  # one of its two trials is still out
