"""Closed-loop evaluation: a mission flown by the ASMC with a residual predictor (Table II), and its runner.

One trial composes four parts, each testable alone: the timing plan (eval/trial_timing.py: which loops run at a
physics step), the hand-over and guard policy (eval/handover.py: who supplies H_hat, prefill, the H_hat filter, the
predictor's frames), the recorder and scores (eval/trial_record.py) and the failure checks (eval/failures.py). What
differs between trials (wind, gusts, sensor noise, initial offset) is drawn per seed (eval/trial_conditions.py); the
mission comes from its registry (control/mission.py: ``mission.name``, ``mission.path``).

Rates. Physics at ``physics_hz``; the predictor is fed one frame (chi_j, chi_dot_j, tau_{j-1}) every 1/data_hz (the
models' training rate) from the same *measured* (noisy) stream the controller sees; the ASMC runs at ``control_hz``,
queries the predictor right after that frame was pushed, and its command is held (ZOH) until the next control step.
The mission starts with ``mission.ground_s`` on the ground, so the buffer is full before lift-off.

Inner loops. The paper's arm runs under ros2_control in torque mode, so the joint rows of eq. (10) are re-evaluated
every 1/joint_hz with H_hat and sigma_hat held, and the attitude rows every 1/attitude_hz with the desired tilt held:
at the control rate alone the light arm's discrete loop is unstable (docs/decisions.md, Controller).

Payload events (grasp, release) come from the mission's event times; a failure ends that trial, is counted, and the
run goes on. ``ClosedLoopRunner`` is the evaluation runner (eval/runner.py) that flies every cell.
"""

from __future__ import annotations

import copy
import csv
import math
import multiprocessing as mp
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np

from aermani.atomic_files import atomic_write, write_text
from aermani.control.asmc import AdaptiveSlidingModeController
from aermani.control.mission import make_mission
from aermani.conventions import check_rate_divides, dataclass_from_dict, to_plain
from aermani.eval.failures import FAILURES, FailureCheck, FailureConfig
from aermani.eval.handover import FRAME_TAUS, PREFILLS, PRIORS, FrameFeed, HandoverPolicy
from aermani.eval.metrics import cell_name, table2_markdown, write_metrics_json
from aermani.eval.trial_conditions import TrialConditions, TrialWind
from aermani.eval.trial_record import SCORES, TrialRecorder
from aermani.eval.trial_timing import TimingPlan
from aermani.runtime.predictor_options import PredictorOptions

__all__ = ["FAILURES", "ClosedLoopConfig", "ClosedLoopRunner", "FailureConfig", "run_closed_loop", "run_trial",
           "summarize", "validate"]


RUNNER = "aermani.eval.closed_loop.ClosedLoopRunner"


@dataclass
class ClosedLoopConfig:
    """eval=closed_loop's schema (conf/eval/closed_loop.yaml): the Table II protocol, the runner that flies it and
    the configs it flies with. Why the rates, the hand-over, the filter and the guards are what they are:
    docs/decisions.md."""

    _target_: str = RUNNER
    name: str = "closed_loop"
    payloads_g: list = field(default_factory=lambda: [300, 500])
    speeds: list = field(default_factory=lambda: [0.5, 1.0])  # metric names keep the full value: p300_v0.75
    trials: int = 10  # per cell; trial i of a cell flies seed + i
    workers: int = 2
    physics_hz: float = 400.0  # the trial's simulator rate (replaces sim.physics_hz)
    control_hz: float = 50.0  # the ASMC (replaces controller.control_hz)
    data_hz: float = 100.0  # predictor frames (the models' training rate)
    attitude_hz: float = 400.0  # inner attitude loop (rows 3-5, references held; = control_hz: none)
    joint_hz: float = 400.0  # servo-rate arm rows (ros2_control torque mode; = control_hz: none)
    h_prior: str = "auto"  # auto | none | nominal (auto: nominal for the controller alone, none with a model)
    # zero: Algorithm 1 (H_hat = 0 until the buffer is full; it cannot hold the vehicle); nominal: H_nom until the
    # buffer is full and z >= prefill_min_z (eval/handover.py)
    prefill: str = "nominal"
    prefill_min_z: float = 0.8  # [m] the floor of the training flights
    h_filter_hz: float | None = 2.0  # low-pass on the learned H_hat (null: none)
    frame_tau: str = "last"  # last | mean (command averaged over the frame interval)
    # What each trial seed draws (eval/trial_conditions.py):
    initial_offset_xy_m: float = 0.05  # start offset x, y ~ N(0, 0.05^2) m each
    initial_offset_yaw_deg: float = 2.0  # start yaw ~ N(0, 2^2) deg
    # each trial's drawn wind (TrialWind: mean + Ornstein-Uhlenbeck gusts); null: trials without wind
    wind: Optional[TrialWind] = field(default_factory=TrialWind)
    sensor_noise: bool | None = True  # sensor noise on (null: as the sim config says), the sim's seeded draw
    plots: bool = True  # figures of the first trial of each cell
    progress: bool = True  # a progress bar with ETA on stderr, one line per finished cell
    mp_context: str = "fork"
    failure: FailureConfig = field(default_factory=FailureConfig)
    # The configs a trial flies with; conf/eval/closed_loop.yaml wires in the run's (${controller}, ...).
    seed: int = 0  # the first trial seed of every cell
    predictor: Any = field(default_factory=dict)  # PredictorOptions fields: how each worker runs the checkpoint
    controller: Any = field(default_factory=dict)
    mission: Any = field(default_factory=dict)
    sim: Any = field(default_factory=dict)

    def __post_init__(self):
        if isinstance(self.failure, dict):
            self.failure = dataclass_from_dict(FailureConfig, self.failure, "closed_loop.failure")
        for key, allowed in (("h_prior", PRIORS), ("prefill", PREFILLS), ("frame_tau", FRAME_TAUS)):
            if getattr(self, key) not in allowed:
                raise ValueError(f"closed_loop.{key}={getattr(self, key)!r}; allowed: {allowed}")
        if self.h_filter_hz is not None and not float(self.h_filter_hz) > 0:
            raise ValueError(f"closed_loop.h_filter_hz must be null or > 0, got {self.h_filter_hz}")
        if not math.isfinite(float(self.prefill_min_z)):
            raise ValueError(f"closed_loop.prefill_min_z must be a finite height [m], got {self.prefill_min_z}")
        if int(self.trials) < 1 or int(self.workers) < 1:
            raise ValueError(f"closed_loop.trials and workers must be >= 1, got {self.trials}, {self.workers}")
        if not self.payloads_g or not self.speeds:
            raise ValueError("closed_loop.payloads_g and speeds must be non-empty lists")
        for v in self.speeds:
            if not float(v) > 0:
                raise ValueError(f"closed_loop.speeds must be > 0 m/s, got {v}")
        if isinstance(self.wind, dict):
            self.wind = dataclass_from_dict(TrialWind, self.wind, "closed_loop.wind")
        check_rate_divides(self.physics_hz, self.data_hz, "physics_hz", "data_hz")
        check_rate_divides(self.data_hz, self.control_hz, "data_hz", "control_hz")
        for inner in ("joint_hz", "attitude_hz"):
            check_rate_divides(self.physics_hz, getattr(self, inner), "physics_hz", inner)
            check_rate_divides(getattr(self, inner), self.control_hz, inner, "control_hz")
        # OnlinePredictor's keyword arguments: the options that are set (null keeps the predictor's own default)
        self.predictor = PredictorOptions.from_cfg(self.predictor).online_kwargs()

    @classmethod
    def from_dict(cls, d) -> "ClosedLoopConfig":
        return d if isinstance(d, ClosedLoopConfig) else dataclass_from_dict(cls, to_plain(d), "closed_loop")


def trial_sim_params(cfg: ClosedLoopConfig, cond: TrialConditions | None = None):
    """The simulator a trial flies: the sim config with the protocol's physics rate and effects (wind: eval.wind,
    sensor noise: eval.sensor_noise unless null) and, given the trial's conditions, its drawn wind (the mean added to
    sim.aero.wind_mean, the gust std). These are the only sim settings the protocol sets; check_sim_config refuses a
    sim config that sets them otherwise, since it would not be used."""
    from aermani.sim.params import SimParams

    sim = copy.deepcopy(dict(cfg.sim))
    sim["physics_hz"] = cfg.physics_hz
    effects = {**dict(sim.get("effects") or {}), "wind": cfg.wind is not None}
    if cfg.sensor_noise is not None:
        effects["sensor_noise"] = bool(cfg.sensor_noise)
    sim["effects"] = effects
    if cond is not None and cfg.wind is not None:
        aero = dict(sim.get("aero") or {})
        base = np.asarray(aero.get("wind_mean", SimParams().aero.wind_mean), float)
        aero.update(wind_mean=(base + cond.wind_mean).tolist(), gust_std=cond.gust_std)
        sim["aero"] = aero
    return SimParams.from_dict(sim)


def check_sim_config(cfg: ClosedLoopConfig) -> None:
    """Refuse sim settings that a closed-loop trial replaces (ValueError naming the setting that rules instead)."""
    from aermani.sim.params import SimParams

    given, default = SimParams.from_dict(cfg.sim), SimParams()
    replaced = [("physics_hz", given.physics_hz, default.physics_hz, "eval.physics_hz"),
                ("effects.wind", given.effects.wind, default.effects.wind,
                 "eval.wind (each trial draws its own wind; eval.wind=null: none)")]
    if cfg.wind is not None:
        replaced.append(("aero.gust_std", given.aero.gust_std, default.aero.gust_std, "eval.wind.gust_std_ms"))
    if cfg.sensor_noise is not None:
        replaced.append(("effects.sensor_noise", given.effects.sensor_noise, default.effects.sensor_noise,
                         "eval.sensor_noise (null: the sim's)"))
    for key, value, default_value, rule in replaced:
        if value != default_value and not (key == "physics_hz" and value == cfg.physics_hz):
            raise ValueError(f"sim.{key}={value} is not used by a closed-loop trial, which takes {rule}; set that "
                             f"instead")


def _mission(cfg: ClosedLoopConfig, speed: float, rest_z: float):
    m = {**dict(cfg.mission), "speed": float(speed)}
    if m.get("start_z") is None:
        m["start_z"] = rest_z
    return make_mission(m)


def _controller(cfg: ClosedLoopConfig, params) -> AdaptiveSlidingModeController:
    return AdaptiveSlidingModeController({**cfg.controller, "control_hz": cfg.control_hz}, params)


def validate(cfg: ClosedLoopConfig):
    """Every config error surfaces here, before any flight: returns (SimParams, rest height)."""
    check_sim_config(cfg)
    params = trial_sim_params(cfg)
    ctrl = _controller(cfg, params)
    rest_z = float(params.vehicle.gear_height)
    for p in cfg.payloads_g:
        if not 0 <= float(p) / 1000.0 <= params.payload.max_mass:
            raise ValueError(f"closed_loop.payloads_g contains {p} g; allowed 0..{params.payload.max_mass * 1000:g} g "
                             f"(sim.payload.max_mass)")
    # A reference that needs more tilt than the controller may command cannot be followed by any residual model.
    lim = ctrl.cfg.max_tilt_deg
    for v in cfg.speeds:
        mission = _mission(cfg, v, rest_z)
        tilt, t_peak, a_xy = mission.required_tilt(params.gravity)
        if tilt > lim:
            raise ValueError(
                f"mission {mission.cfg.name}/{mission.cfg.path} at speed {v} m/s asks {a_xy:.1f} m/s^2 horizontal "
                f"acceleration (t = {t_peak:.2f} s), a tilt of {tilt:.1f} deg, more than the controller's "
                f"max_tilt_deg {lim:g}; lower closed_loop.speeds or choose mission.ramp_fraction near 0.2")
    return params, rest_z


# ------------------------------------------------------------------------------------------------ one trial
def _make_predictor(spec, options: dict):
    """The flight predictor of one worker process: built there, since an online predictor holds its buffer."""
    if spec is None:
        return None
    from aermani.runtime.artifact import Artifact

    if isinstance(spec, (str, Path, Artifact)):
        from aermani.runtime.online import OnlinePredictor

        return OnlinePredictor(spec, **options)
    if callable(spec) and not hasattr(spec, "estimate"):
        return spec()
    return spec  # already a predictor-like object (in-process runs)


def _nan(x):
    return float("nan") if x is None else x


def run_trial(cfg: ClosedLoopConfig, payload_g: float, speed: float, seed: int, predictor=None,
              keep_log: bool = False, sim_factory=None) -> dict:
    """Fly the mission once. ``predictor``: None or an object with reset/push/ready/estimate/last_latency_s.
    ``sim_factory(params, seed)`` overrides the simulator (tests). Returns per-trial scores (+ 'log')."""
    cond = TrialConditions.draw(seed, cfg.initial_offset_xy_m, cfg.initial_offset_yaw_deg, cfg.wind)
    params = trial_sim_params(cfg, cond)
    rest_z = float(params.vehicle.gear_height)
    mission = _mission(cfg, speed, rest_z)
    ctrl = _controller(cfg, params)
    plan = TimingPlan.from_config(cfg, mission.duration)
    policy = HandoverPolicy.from_config(cfg, predictor, params)
    feed = FrameFeed(predictor, cfg.frame_tau)
    checks = FailureCheck(cfg.failure, mission, rest_z)
    rec = TrialRecorder()
    if sim_factory is None:
        from aermani.sim.vehicle import AerialManipulatorSim

        sim = AerialManipulatorSim(params, seed=int(seed), gui=False)
    else:
        sim = sim_factory(params, int(seed))
    if predictor is not None:
        predictor.reset()
    mass = float(payload_g) / 1000.0
    tau = np.zeros(8)
    h_hat = np.zeros(8)
    reason = t_fail = attach_t = detach_t = None
    wall0 = time.perf_counter()
    k = 0
    try:
        sim.reset(cond.start_state(mission.start_state()))
        for k in range(plan.n_steps):
            t, tick = plan.time(k), plan.ticks(k)
            if tick.measure:
                chi_m, chi_dot_m = sim.measure()
            if tick.data:
                feed.push(chi_m, chi_dot_m, tau)
            if tick.control:
                chi_d, chi_dot_d, chi_ddot_d = mission.reference(t)
                h_hat = policy.h_hat(t, chi_m, chi_ddot_d)
                tau = ctrl.command(chi_m, chi_dot_m, chi_d, chi_dot_d, chi_ddot_d, h_hat=h_hat, h_slope=policy.slope)
                if policy.slope is not None:  # a control-affine H_hat: the one solved with the command
                    h_hat = ctrl.last_h_hat
                rec.record(t, sim.true_state()[0], ctrl.last_chi_d, tau, h_hat, mission.phase(t))
            elif tick.joint or tick.attitude:
                # Inner loops: the same law on the arm / attitude rows with a fresh reading, H_hat and sigma_hat held.
                tau = tau.copy()
                if tick.joint:
                    tau[6:] = ctrl.joint_rows(chi_m, chi_dot_m, *mission.reference(t), h_hat=h_hat)
                if tick.attitude:
                    tau[3:6] = ctrl.attitude_rows(chi_m, chi_dot_m, h_hat=h_hat)
            if tick.command:
                if np.all(np.isfinite(tau)):
                    sim.set_command(tau)
                else:
                    reason = "nan"
            if tick.data and reason is None:
                reason = checks.check(*sim.true_state(), t, time.perf_counter() - wall0)
            if reason is not None:
                t_fail = t
                break
            if mission.t_grasp is not None and attach_t is None and t >= mission.t_grasp and mass > 0:
                sim.attach_payload(mass)
                attach_t = t
            if mission.t_release is not None and attach_t is not None and detach_t is None and t >= mission.t_release:
                sim.release_payload()
                detach_t = t
            feed.applied(tau)
            sim.step(1)
    except Exception as exc:  # a crashing physics step is a failed trial, not a crashed evaluation
        reason, t_fail = f"exception:{type(exc).__name__}:{exc}"[:200], plan.time(k)
    finally:
        try:
            sim.close()
        except Exception:
            pass
    res = rec.score(mission.liftoff_t)
    res.update(payload_g=float(payload_g), speed=float(speed), seed=int(seed), failed=reason is not None,
               failure=reason or "", t_fail=_nan(t_fail), t_attach=_nan(attach_t), t_detach=_nan(detach_t),
               t_handover=_nan(policy.t_handover), wall_s=time.perf_counter() - wall0,
               flown_s=float(t_fail if t_fail is not None else plan.time(k)),
               sigma_hat_final=float(np.max(ctrl.sigma_hat)), latency_ms=policy.latency_ms,
               wind_speed=float(np.linalg.norm(cond.wind_mean)) if params.effects.wind else 0.0,
               affine_steps=ctrl.affine_steps, affine_fallbacks=ctrl.affine_fallbacks)
    if keep_log:
        res["log"] = rec.arrays()
        res["log"]["events"] = mission.events
    return res


# --------------------------------------------------------------------------------------------- many trials
_WORKER: dict = {}


def _worker_init(predictor_spec, options):
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass
    _WORKER["predictor"] = _make_predictor(predictor_spec, options)


def _worker_trial(job):
    cfg, payload_g, speed, seed, keep_log = job
    return run_trial(cfg, payload_g, speed, seed, predictor=_WORKER.get("predictor"), keep_log=keep_log)


def _jobs(cfg: ClosedLoopConfig, keep_first: bool) -> list:
    """Every (cfg, payload, speed, seed, keep_log) flight, cell by cell; the first trial of a cell keeps its log."""
    return [(cfg, float(p), float(v), int(cfg.seed) + i, keep_first and i == 0)
            for p in cfg.payloads_g for v in cfg.speeds for i in range(int(cfg.trials))]


def check_flies_in_sim(vehicle, what: str = "this checkpoint",
                       instead: str = "score it with eval=open_loop on its data") -> None:
    """The closed loop flies the simulated arm: a model of another vehicle has nothing to predict there."""
    from aermani.errors import UserError
    from aermani.vehicle import arm_vehicle

    if vehicle != arm_vehicle():
        raise UserError(f"eval=closed_loop flies the simulated arm vehicle; {what} is vehicle {vehicle.name!r}'s "
                        f"({instead})")


class ClosedLoopRunner:
    """Table II as an evaluation runner (eval/runner.py): every cell (payload x speed) flown ``trials`` times.

    Built from ClosedLoopConfig's fields (the eval=closed_loop node; every config error is refused here, once,
    before any flight). out_dir: where plots, closed_loop_trials.csv, closed_loop_table.md, table.md and
    metrics.json go (None: nothing is written). method: the table's row name (default: the controller, + H_hat
    with a predictor)."""

    def __init__(self, out_dir=None, method: str | None = None, **config):
        self.cfg = ClosedLoopConfig.from_dict(config)
        self.name = self.cfg.name
        self.out_dir = None if out_dir is None else Path(out_dir)
        self.method = method
        validate(self.cfg)

    def check(self, predictor) -> None:
        """Refuse a checkpoint (an Artifact; None: the controller alone) of another vehicle than the arm."""
        if predictor is not None:
            check_flies_in_sim(predictor.vehicle)

    def run(self, predictor=None) -> dict:
        """Fly every cell and return the flat metrics (docs/design.md §8).

        predictor: None (the controller alone), a loaded checkpoint (runtime.artifact.Artifact) or its path (each
        worker builds its OnlinePredictor from it with the ``predictor`` options), or a picklable zero-argument
        factory returning a predictor-like object."""
        from aermani.eval.flight_progress import FlightProgress

        cfg = self.cfg
        controller = "ASMC + integral" if cfg.controller.get("integral") else "ASMC"
        method = self.method or (controller if predictor is None else f"{controller} + H_hat")
        jobs = _jobs(cfg, bool(cfg.plots and self.out_dir is not None))
        wall0 = time.perf_counter()
        workers = min(int(cfg.workers), len(jobs))
        with FlightProgress(cfg.payloads_g, cfg.speeds, int(cfg.trials), method, enabled=cfg.progress) as bar:
            if workers == 1:
                results = _fly_here(jobs, predictor, cfg.predictor, bar)
            else:
                ctx = mp.get_context(cfg.mp_context)
                with ctx.Pool(workers, initializer=_worker_init, initargs=(predictor, cfg.predictor)) as pool:
                    results = [bar.done(r) for r in pool.imap(_worker_trial, jobs, chunksize=1)]
        metrics = summarize(results, cfg)
        metrics["closed_loop/wall_s"] = time.perf_counter() - wall0
        if self.out_dir is not None:
            write_outputs(results, metrics, cfg, self.out_dir, method)
        return metrics


def _fly_here(jobs: list, predictor, options: dict, bar) -> list:
    """The flights in this process, as one worker flies them (one torch thread); the caller's thread count and
    no predictor are left behind (a training run calls this between its steps)."""
    import torch

    threads = torch.get_num_threads()
    try:
        _worker_init(predictor, options)
        return [bar.done(_worker_trial(j)) for j in jobs]
    finally:
        _WORKER.clear()
        torch.set_num_threads(threads)


def run_closed_loop(cfg, predictor=None, out_dir=None, method: str | None = None) -> dict:
    """``ClosedLoopRunner(out_dir, method, **cfg).run(predictor)``; cfg: a ClosedLoopConfig or a dict of its
    fields."""
    fields = asdict(cfg) if isinstance(cfg, ClosedLoopConfig) else to_plain(cfg)
    return ClosedLoopRunner(out_dir, method, **fields).run(predictor)


def cell_results(results: list, payload_g: float, speed: float) -> list:
    return [r for r in results if r["payload_g"] == float(payload_g) and r["speed"] == float(speed)]


def summarize_cell(rs: list) -> dict:
    """Mean and std of the scores over the cell's trials that did not fail, and the failure count."""
    ok = [r for r in rs if not r["failed"]]
    arr = lambda name: np.array([r[name] for r in ok], float)  # noqa: E731
    nan = float("nan")
    out = {"rmse_mean": float(np.mean(arr("rmse"))) if ok else nan,
           "rmse_std": float(np.std(arr("rmse"))) if ok else nan, "failures": len(rs) - len(ok), "trials": len(rs)}
    for name in SCORES[1:]:
        out[f"{name}_mean"] = float(np.mean(arr(name))) if ok else nan
    return out


def summarize(results: list, cfg: ClosedLoopConfig) -> dict:
    out = {}
    for p in cfg.payloads_g:
        for v in cfg.speeds:
            key = f"closed_loop/{cell_name(p, v)}"
            out.update({f"{key}/{k}": x for k, x in summarize_cell(cell_results(results, p, v)).items()})
    lat = [x for r in results for x in r["latency_ms"]]
    out["closed_loop/latency_ms_p50"] = float(np.percentile(lat, 50)) if lat else float("nan")
    out["closed_loop/latency_ms_p99"] = float(np.percentile(lat, 99)) if lat else float("nan")
    out["closed_loop/failures"] = int(sum(r["failed"] for r in results))
    if any(r.get("affine_steps") for r in results):  # a control-affine model's solves and fallbacks (control/asmc.py)
        out["closed_loop/affine_steps"] = int(sum(r["affine_steps"] for r in results))
        out["closed_loop/affine_fallbacks"] = int(sum(r["affine_fallbacks"] for r in results))
    out["closed_loop/trials"] = len(results)
    return out


CSV_FIELDS = ("payload_g", "speed", "seed", "rmse", "max_err", "att_rmse", "joint_rmse", "effort_force",
              "effort_torque", "failed", "failure", "t_fail", "t_attach", "t_detach", "t_handover", "sigma_hat_final",
              "wind_speed", "wall_s")

AFFINE_FIELDS = ("affine_steps", "affine_fallbacks")  # a control-affine model's flights only


def write_outputs(results, metrics, cfg, out_dir: Path, method: str) -> None:
    """Plots first, the summary (closed_loop_table.md, then metrics.json) last, each file atomically: a run that
    fails here (a full disk) leaves no summary that looks finished."""
    if cfg.plots:
        from aermani.eval.plots import plot_mission, plot_tracking_error

        for r in results:
            if "log" in r:
                name = cell_name(r["payload_g"], r["speed"])
                plot_mission(r["log"], out_dir / "plots" / f"{name}_path.png", title=f"{method} {name}")
                plot_tracking_error(r["log"], out_dir / "plots" / f"{name}_error.png", title=f"{method} {name}")
    fields = CSV_FIELDS + (AFFINE_FIELDS if "closed_loop/affine_steps" in metrics else ())
    with atomic_write(out_dir / "closed_loop_trials.csv") as tmp, open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(fields)
        for r in results:
            w.writerow([r[k] for k in fields])
    table = table2_markdown(metrics, method, cfg.payloads_g, cfg.speeds)
    write_text(out_dir / "closed_loop_table.md", table)
    write_text(out_dir / "table.md", table)  # every evaluation's table under one name
    write_metrics_json(out_dir / "metrics.json", metrics)
