"""Closed-loop evaluation: the pick-and-place mission flown by the ASMC with a residual predictor (Table II).

Rates. Physics at ``physics_hz`` (400), the predictor fed one frame (chi_j, chi_dot_j, tau_{j-1}) every
1/data_hz (100 Hz, the rate the models were trained on) from the same *measured* (noisy) stream the controller
sees, where tau_{j-1} is the command held over the last frame interval; the ASMC runs at ``control_hz`` (50)
on every other frame, queries the predictor right after that frame was pushed, and its command is held (ZOH)
until the next control step. Algorithm 1: H_hat = 0 until the buffer holds L+1 frames (``prefill: zero``; the
mission starts with ``mission.ground_s`` on the ground, so the buffer is full before lift-off); see the guards below.

Arm rows at the servo rate (``joint_hz``, default 400). The paper's arm runs under ros2_control in torque
mode, i.e. the joint rows of eq. (10) are closed at the servo/hardware-interface rate with fresh encoder readings
while the flight rows run at 50 Hz; here the same law on rows 6, 7 is re-evaluated every 1/joint_hz with H_hat and
sigma_hat held. Measured why: at joint_hz = 50 (ZOH) the coupled arm (free-base joint inertia eigenvalues 0.012 and
0.045 kg m^2 with the disc armature; Kd = Lambda + Mbar Phi = 3.06, dt Kd / J_min = 5 > 2) limit-cycles with period
two control steps: commands of +-10 N m against the 3 N m servo limit, joint RMSE 1.1 rad over the mission. At
400 Hz dt Kd / J_min = 0.6 and the joint RMSE in transit is 0.02 rad.

Learned-predictor guards (the same for every model; conf/eval/closed_loop.yaml turns them on, measured on the
trained MLP, outputs/zoo/baselines/mlp, 300 g 0.5 m/s seed 0, controller rate_filter_hz 8):
  ``prefill: nominal`` - the first-principles H_nom (below) supplies H_hat until the predictor's buffer is full AND the
    measured height is >= ``prefill_min_z`` (0.8 m, the floor of the training flights, which start in hover at 1 m and
    never touch the ground); the hand-over is latched. Algorithm 1's H_hat = 0 before the buffer is full cannot hold
    the vehicle (no gravity in H_hat: the commanded force is ~horizontal, the desired tilt saturates at max_tilt,
    attitude torques reach 270 N m on the ground), and those frames are far outside the training set: with
    prefill=zero the MLP's H_hat alternates +-200 N per control step and the trial fails off_path at 1.4 s.
  ``predictor.clip_frames_std`` (4) - every normalized frame feature clipped to +-4 training std (OnlinePredictor).
    The ASMC's roll/pitch torques (normalized-unit gains, 400 Hz attitude loop, sensor noise) sit 15-66 training std
    out (the 100 Hz PID of the training flights: tau_roll std 0.066 N m), and the MLP's tau_prev -> H map (dH_z/dtau_z
    1.23, dH_x/dtau_pitch -1.1, dH_y/dtau_roll 0.8 at the mean frame) turns that into H_hat jitter. Without it every
    variant tried failed (flip / off_path / ground_impact 1-3 s after the hand-over).
  ``h_filter_hz`` (2) - first-order low-pass on the predictor's estimate at the control rate. The estimate feeds the
    force, whose direction is the desired tilt, differentiated twice for the attitude rows: 4 N of H_hat jitter
    becomes a saturating attitude command. With the frame clip alone the mission flies at 0.90 m RMSE (att 0.55 rad),
    with the filter too at 0.054 m (att 0.03 rad); 5 Hz: 0.42 m.
  ``frame_tau: mean`` (time average of the command applied over the last 10 ms, the training's ZOH interval, instead
    of the inner-loop command held at the frame) was measured and not needed (0.35 vs 0.42 m with clip + 5 Hz).
  ``predictor.clip_h_std`` (output clip to the training mean +- k std) alone does not prevent the failure (off_path).

H_hat handed to the controller = h_prior(chi, chi_ddot_d) + predictor estimate. ``h_prior``: "nominal" is the
first-principles gravity/inertia model (aermani.control.nominal), "none" is zero, "auto" (default) is
"nominal" for the controller alone (no predictor: the paper's ASMC row) and "none" with a learned predictor,
whose H already holds gravity.

Failures (checked on the true state at the data rate; a failure ends that trial, is counted, the run goes on):
"nan" (non-finite state or command), "flip" (|roll| or |pitch| > max_tilt_deg), "ground_impact" (base within
min_height of its rest height during the airborne phases, or descending faster than hard_hit_speed near the
ground), "off_path" (farther than off_path_m from the reference path), "timeout" (wall clock), "exception".
Scores use the true state at the control steps from lift-off to the end: position RMSE [m] (RMS of |p - p_d|,
the paper's score), max position error, attitude RMSE (roll/pitch against the controller's desired tilt, yaw),
joint RMSE [rad], control effort (RMS force [N] and RMS of the torque rows [N m]).
"""

from __future__ import annotations

import csv
import math
import multiprocessing as mp
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from aermani.control.asmc import AdaptiveSlidingModeController
from aermani.control.mission import FLIGHT_PHASES, PickPlaceMission
from aermani.conventions import CHI_DIM, check_rate_divides, dataclass_from_dict
from aermani.eval.metrics import cell_name, table2_markdown, write_metrics_json

PRIORS = ("auto", "none", "nominal")
PREFILLS = ("zero", "nominal")
FRAME_TAUS = ("last", "mean")
FAILURES = ("nan", "flip", "ground_impact", "off_path", "timeout", "exception")


@dataclass
class FailureConfig:
    max_tilt_deg: float = 90.0
    min_height: float = 0.05  # above the rest height, during airborne phases
    hard_hit_speed: float = 2.0  # [m/s] downward, within 0.1 m of the rest height
    off_path_m: float = 2.0
    max_wall_s: float = 600.0


@dataclass
class ClosedLoopConfig:
    payloads_g: list = field(default_factory=lambda: [300, 500])
    speeds: list = field(default_factory=lambda: [0.5, 1.0])
    trials: int = 10
    seed: int = 0
    workers: int = 2
    physics_hz: float = 400.0
    control_hz: float = 50.0
    data_hz: float = 100.0
    joint_hz: float = 400.0  # servo-rate loop for the arm rows between control steps (= control_hz: none)
    attitude_hz: float = 400.0  # inner loop for the attitude rows between control steps (= control_hz: none)
    h_prior: str = "auto"
    prefill: str = "zero"  # H_hat before the predictor takes over: "zero" (Algorithm 1) or "nominal" (see module doc)
    frame_tau: str = "last"  # tau_{j-1} in the predictor's frames: the command held at the frame ("last") or the
    # time average of the commands applied over the last frame interval ("mean"; differs when inner loops run)
    h_filter_hz: float | None = None  # first-order low-pass on the predictor's estimate (None: none)
    prefill_min_z: float = 0.8  # [m] prefill=nominal: the predictor takes over once the vehicle is this high
    initial_offset_xy_m: float = 0.05  # std of the initial horizontal offset
    initial_offset_yaw_deg: float = 2.0
    wind: bool | None = None  # None: as the sim config says
    sensor_noise: bool | None = None
    plots: bool = True  # figures of the first trial of each cell
    mp_context: str = "fork"
    predictor: dict = field(default_factory=dict)  # OnlinePredictor options (output_step, n_samples, backend)
    failure: FailureConfig = field(default_factory=FailureConfig)
    controller: dict = field(default_factory=dict)
    mission: dict = field(default_factory=dict)
    sim: dict = field(default_factory=dict)

    def __post_init__(self):
        if isinstance(self.failure, dict):
            self.failure = dataclass_from_dict(FailureConfig, self.failure, "closed_loop.failure")
        if self.h_prior not in PRIORS:
            raise ValueError(f"closed_loop.h_prior={self.h_prior!r}; allowed: {PRIORS}")
        if self.prefill not in PREFILLS:
            raise ValueError(f"closed_loop.prefill={self.prefill!r}; allowed: {PREFILLS}")
        if self.frame_tau not in FRAME_TAUS:
            raise ValueError(f"closed_loop.frame_tau={self.frame_tau!r}; allowed: {FRAME_TAUS}")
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
        check_rate_divides(self.physics_hz, self.data_hz, "physics_hz", "data_hz")
        check_rate_divides(self.data_hz, self.control_hz, "data_hz", "control_hz")
        check_rate_divides(self.physics_hz, self.joint_hz, "physics_hz", "joint_hz")
        check_rate_divides(self.joint_hz, self.control_hz, "joint_hz", "control_hz")
        check_rate_divides(self.physics_hz, self.attitude_hz, "physics_hz", "attitude_hz")
        check_rate_divides(self.attitude_hz, self.control_hz, "attitude_hz", "control_hz")

    @classmethod
    def from_dict(cls, d) -> "ClosedLoopConfig":
        if isinstance(d, ClosedLoopConfig):
            return d
        if hasattr(d, "_content"):  # an OmegaConf node
            from omegaconf import OmegaConf

            d = OmegaConf.to_container(d, resolve=True)
        return dataclass_from_dict(cls, d, "closed_loop", drop=("name",))


def _sim_dict(cfg: ClosedLoopConfig) -> dict:
    sim = {k: (dict(v) if isinstance(v, dict) else v) for k, v in dict(cfg.sim).items()}
    sim["physics_hz"] = cfg.physics_hz
    eff = dict(sim.get("effects", {}))
    if cfg.wind is not None:
        eff["wind"] = bool(cfg.wind)
    if cfg.sensor_noise is not None:
        eff["sensor_noise"] = bool(cfg.sensor_noise)
    sim["effects"] = eff
    return sim


def _mission_dict(cfg: ClosedLoopConfig, speed: float, rest_z: float) -> dict:
    m = dict(cfg.mission)
    m["speed"] = float(speed)
    if m.get("start_z") is None:
        m["start_z"] = rest_z
    return m


def validate(cfg: ClosedLoopConfig):
    """Every config error surfaces here, before any flight: returns (SimParams, rest height)."""
    from aermani.sim.params import SimParams

    params = SimParams.from_dict(_sim_dict(cfg))
    ctrl = AdaptiveSlidingModeController({**cfg.controller, "control_hz": cfg.control_hz}, params)
    rest_z = float(params.vehicle.gear_height)
    # A reference that needs more tilt than the controller may command cannot be followed by any residual model.
    a_max = params.gravity * math.tan(math.radians(ctrl.cfg.max_tilt_deg))
    for v in cfg.speeds:
        a_peak, t_peak, _ = PickPlaceMission(_mission_dict(cfg, v, rest_z)).horizontal_peaks()
        if a_peak > a_max:
            raise ValueError(
                f"mission at speed {v} m/s asks {a_peak:.1f} m/s^2 horizontal acceleration (t = {t_peak:.2f} s), more "
                f"than the controller's tilt limit allows (g tan({ctrl.cfg.max_tilt_deg:g} deg) = {a_max:.1f} m/s^2); "
                f"lower closed_loop.speeds or choose mission.ramp_fraction near 0.2"
            )
    for p in cfg.payloads_g:
        if not 0 <= float(p) / 1000.0 <= params.payload.max_mass:
            raise ValueError(
                f"closed_loop.payloads_g contains {p} g; allowed 0..{params.payload.max_mass * 1000:g} g "
                f"(sim.payload.max_mass)"
            )
    return params, rest_z


# ------------------------------------------------------------------------------------------------ one trial
def _make_predictor(spec, options: dict):
    if spec is None:
        return None
    if isinstance(spec, (str, Path)):
        from aermani.runtime.online import make_predictor

        return make_predictor(str(spec), **options)
    if callable(spec) and not hasattr(spec, "estimate"):
        return spec()
    return spec  # already a predictor-like object (in-process runs)


def run_trial(cfg: ClosedLoopConfig, payload_g: float, speed: float, seed: int, predictor=None,
              keep_log: bool = False, sim_factory=None) -> dict:
    """Fly the mission once. ``predictor``: None or an object with reset/push/ready/estimate/last_latency_s.
    ``sim_factory(params, seed)`` overrides the simulator (tests). Returns per-trial scores (+ 'log')."""
    from aermani.control.nominal import NominalResidual
    from aermani.sim.params import SimParams

    params = SimParams.from_dict(_sim_dict(cfg))
    rest_z = float(params.vehicle.gear_height)
    mission = PickPlaceMission(_mission_dict(cfg, speed, rest_z))
    ctrl = AdaptiveSlidingModeController({**cfg.controller, "control_hz": cfg.control_hz}, params)
    prior_mode = cfg.h_prior if cfg.h_prior != "auto" else ("nominal" if predictor is None else "none")
    prior = NominalResidual(params) if prior_mode == "nominal" else None
    # prefill=nominal: the first-principles H_nom stands in for the predictor until it takes over (latched).
    stand_in = NominalResidual(params) if (predictor is not None and cfg.prefill == "nominal" and prior is None) else None
    learned = False  # the predictor's estimate is in H_hat (from the first control step with a full buffer
    # for prefill=zero; for prefill=nominal from the first one with a full buffer at z >= prefill_min_z)
    t_handover = None
    tau_sum, n_sum = np.zeros(CHI_DIM), 0  # applied command summed over the physics steps of the frame interval
    h_learned = None  # the (filtered) predictor estimate
    a_h = 1.0 if not cfg.h_filter_hz else 1.0 - math.exp(-2 * math.pi * float(cfg.h_filter_hz) / cfg.control_hz)
    fc = cfg.failure
    if sim_factory is None:
        from aermani.sim.vehicle import AerialManipulatorSim

        sim = AerialManipulatorSim(params, seed=int(seed), gui=False)
    else:
        sim = sim_factory(params, int(seed))
    if predictor is not None:
        predictor.reset()

    rng = np.random.default_rng([int(seed), 7919])
    chi0 = mission.start_state().copy()
    chi0[:2] += rng.normal(0.0, cfg.initial_offset_xy_m, 2)
    chi0[5] += np.deg2rad(rng.normal(0.0, cfg.initial_offset_yaw_deg))
    n_data = check_rate_divides(cfg.physics_hz, cfg.data_hz, "physics_hz", "data_hz")
    n_ctrl = n_data * check_rate_divides(cfg.data_hz, cfg.control_hz, "data_hz", "control_hz")
    n_joint = check_rate_divides(cfg.physics_hz, cfg.joint_hz, "physics_hz", "joint_hz")
    joint_loop = cfg.joint_hz > cfg.control_hz
    n_att = check_rate_divides(cfg.physics_hz, cfg.attitude_hz, "physics_hz", "attitude_hz")
    att_loop = cfg.attitude_hz > cfg.control_hz
    n_steps = int(math.ceil(mission.duration * cfg.physics_hz))
    mass = float(payload_g) / 1000.0
    tau = np.zeros(CHI_DIM)
    h_hat = np.zeros(CHI_DIM)
    log = {k: [] for k in ("t", "chi", "chi_d", "tau", "h_hat", "phase")}
    latency_ms, reason, t_fail = [], None, None
    attach_t = detach_t = None
    wall0 = time.perf_counter()
    max_tilt = np.deg2rad(fc.max_tilt_deg)
    phase_ids = {p: i for i, p in enumerate(("ground", "takeoff", "to_A", "grasp", "carry", "release", "return", "land"))}
    try:
        sim.reset(chi0)
        for k in range(n_steps):
            t = k / cfg.physics_hz
            data_tick, ctrl_tick = k % n_data == 0, k % n_ctrl == 0
            j_tick = joint_loop and k % n_joint == 0
            a_tick = att_loop and k % n_att == 0
            if data_tick or j_tick or a_tick:
                chi_m, chi_dot_m = sim.measure()
            if data_tick and predictor is not None:
                tau_frame = tau if (cfg.frame_tau == "last" or n_sum == 0) else tau_sum / n_sum
                predictor.push(chi_m, chi_dot_m, tau_frame)  # the command over the last frame interval
                tau_sum[:], n_sum = 0.0, 0
            if ctrl_tick:
                chi_d, chi_dot_d, chi_ddot_d = mission.reference(t)
                h_hat = np.zeros(CHI_DIM) if prior is None else prior(chi_m, chi_ddot_d)
                if not learned and predictor is not None and predictor.ready:
                    learned = stand_in is None or chi_m[2] >= cfg.prefill_min_z
                    t_handover = t if learned else None
                if learned:
                    est = np.asarray(predictor.estimate(), float)
                    h_learned = est if h_learned is None else h_learned + a_h * (est - h_learned)
                    h_hat = h_hat + h_learned
                    latency_ms.append(1e3 * float(predictor.last_latency_s))
                elif stand_in is not None:
                    h_hat = stand_in(chi_m, chi_ddot_d)  # prior is None here (h_prior none)
                tau = ctrl.command(chi_m, chi_dot_m, chi_d, chi_dot_d, chi_ddot_d, h_hat=h_hat)
                log["t"].append(t)
                log["chi"].append(sim.true_state()[0])
                log["chi_d"].append(ctrl.last_chi_d.copy())
                log["tau"].append(tau.copy())
                log["h_hat"].append(h_hat.copy())
                log["phase"].append(phase_ids[mission.phase(t)])
            elif j_tick or a_tick:
                # Inner loops: the same law on the arm / attitude rows with a fresh reading, H_hat and sigma_hat held.
                tau = tau.copy()
                if j_tick:
                    tau[6:] = ctrl.joint_rows(chi_m, chi_dot_m, *mission.reference(t), h_hat=h_hat)
                if a_tick:
                    tau[3:6] = ctrl.attitude_rows(chi_m, chi_dot_m, h_hat=h_hat)
            if ctrl_tick or j_tick or a_tick:
                if np.all(np.isfinite(tau)):
                    sim.set_command(tau)
                else:
                    reason = "nan"
            if data_tick:
                reason = reason or _check_failure(sim, mission, t, rest_z, fc, max_tilt)
                if reason is None and time.perf_counter() - wall0 > fc.max_wall_s:
                    reason = "timeout"
            if reason is not None:
                t_fail = t
                break
            if mission.t_grasp is not None and attach_t is None and t >= mission.t_grasp and mass > 0:
                sim.attach_payload(mass)
                attach_t = t
            if mission.t_release is not None and attach_t is not None and detach_t is None and t >= mission.t_release:
                sim.release_payload()
                detach_t = t
            tau_sum += tau
            n_sum += 1
            sim.step(1)
    except Exception as exc:  # a crashing physics step is a failed trial, not a crashed evaluation
        reason, t_fail = f"exception:{type(exc).__name__}:{exc}"[:200], (k / cfg.physics_hz)
    finally:
        try:
            sim.close()
        except Exception:
            pass
    res = _score(log, mission)
    res.update(payload_g=float(payload_g), speed=float(speed), seed=int(seed), failed=reason is not None,
               failure=reason or "", t_fail=t_fail if t_fail is not None else float("nan"),
               t_attach=attach_t if attach_t is not None else float("nan"),
               t_detach=detach_t if detach_t is not None else float("nan"),
               t_handover=t_handover if t_handover is not None else float("nan"),
               wall_s=time.perf_counter() - wall0, sigma_hat_final=float(np.max(ctrl.sigma_hat)),
               latency_ms=latency_ms)
    if keep_log:
        res["log"] = {k: np.asarray(v) for k, v in log.items()}
        res["log"]["events"] = mission.events
    return res


def _check_failure(sim, mission, t, rest_z, fc: FailureConfig, max_tilt) -> str | None:
    chi, chi_dot = sim.true_state()
    if not (np.all(np.isfinite(chi)) and np.all(np.isfinite(chi_dot))):
        return "nan"
    if abs(chi[3]) > max_tilt or abs(chi[4]) > max_tilt:
        return "flip"
    height = chi[2] - rest_z
    if (mission.phase(t) in FLIGHT_PHASES and height < fc.min_height) or (height < 0.1 and chi_dot[2] < -fc.hard_hit_speed):
        return "ground_impact"
    if mission.path_distance(chi[:3]) > fc.off_path_m:
        return "off_path"
    return None


def _score(log: dict, mission: PickPlaceMission) -> dict:
    nan = float("nan")
    if not log["t"]:
        return dict(rmse=nan, max_err=nan, att_rmse=nan, joint_rmse=nan, effort_force=nan, effort_torque=nan, n=0)
    t = np.asarray(log["t"])
    chi, chi_d, tau = np.asarray(log["chi"]), np.asarray(log["chi_d"]), np.asarray(log["tau"])
    m = t >= mission.segments[1][1] if len(mission.segments) > 1 else np.ones_like(t, bool)  # from lift-off
    if not m.any():
        m = np.ones_like(t, bool)
    e = chi[m] - chi_d[m]
    e[:, 3:6] = (e[:, 3:6] + np.pi) % (2 * np.pi) - np.pi
    pe = np.linalg.norm(e[:, :3], axis=1)
    fin = lambda x: float(x) if np.isfinite(x) else nan  # noqa: E731
    return dict(
        rmse=fin(np.sqrt(np.mean(pe**2))), max_err=fin(np.max(pe)),
        att_rmse=fin(np.sqrt(np.mean(np.sum(e[:, 3:6] ** 2, axis=1)))),
        joint_rmse=fin(np.sqrt(np.mean(np.sum(e[:, 6:] ** 2, axis=1)))),
        effort_force=fin(np.sqrt(np.mean(np.sum(tau[m, :3] ** 2, axis=1)))),
        effort_torque=fin(np.sqrt(np.mean(np.sum(tau[m, 3:] ** 2, axis=1)))), n=int(m.sum()),
    )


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


def run_closed_loop(cfg, predictor=None, out_dir=None) -> dict:
    """Fly every cell (payload x speed) ``trials`` times and return the flat metrics (DESIGN section 8).

    cfg: ClosedLoopConfig or a dict of its fields; ``controller``, ``mission`` and ``sim`` hold those configs.
    predictor: None (controller alone), a checkpoint path (each worker builds its OnlinePredictor), or a
        picklable zero-argument factory returning a predictor-like object.
    out_dir: where metrics.json (merged), closed_loop_trials.csv, closed_loop_table.md and plots go."""
    cfg = ClosedLoopConfig.from_dict(cfg)
    validate(cfg)
    jobs, first = [], set()
    for p in cfg.payloads_g:
        for v in cfg.speeds:
            for i in range(int(cfg.trials)):
                keep = bool(cfg.plots and out_dir is not None and (p, v) not in first)
                first.add((p, v))
                jobs.append((cfg, float(p), float(v), int(cfg.seed) + i, keep))
    wall0 = time.perf_counter()
    workers = min(int(cfg.workers), len(jobs))
    if workers == 1:
        _worker_init(predictor, cfg.predictor)
        results = [_worker_trial(j) for j in jobs]
    else:
        ctx = mp.get_context(cfg.mp_context)
        with ctx.Pool(workers, initializer=_worker_init, initargs=(predictor, cfg.predictor)) as pool:
            results = pool.map(_worker_trial, jobs, chunksize=1)
    wall = time.perf_counter() - wall0
    metrics = summarize(results, cfg)
    metrics["closed_loop/wall_s"] = wall
    if out_dir is not None:
        write_outputs(results, metrics, cfg, Path(out_dir), "ASMC" if predictor is None else "ASMC + H_hat")
    return metrics


def summarize(results: list, cfg: ClosedLoopConfig) -> dict:
    out, lat = {}, []
    for p in cfg.payloads_g:
        for v in cfg.speeds:
            rs = [r for r in results if r["payload_g"] == float(p) and r["speed"] == float(v)]
            ok = [r for r in rs if not r["failed"]]
            key = f"closed_loop/{cell_name(p, v)}"
            arr = lambda name: np.array([r[name] for r in ok], float)  # noqa: E731
            mean = lambda name: float(np.mean(arr(name))) if ok else float("nan")  # noqa: E731
            out[f"{key}/rmse_mean"] = mean("rmse")
            out[f"{key}/rmse_std"] = float(np.std(arr("rmse"))) if ok else float("nan")
            out[f"{key}/failures"] = len(rs) - len(ok)
            out[f"{key}/trials"] = len(rs)
            for name in ("max_err", "att_rmse", "joint_rmse", "effort_force", "effort_torque"):
                out[f"{key}/{name}_mean"] = mean(name)
    for r in results:
        lat.extend(r["latency_ms"])
    out["closed_loop/latency_ms_p50"] = float(np.percentile(lat, 50)) if lat else float("nan")
    out["closed_loop/latency_ms_p99"] = float(np.percentile(lat, 99)) if lat else float("nan")
    out["closed_loop/failures"] = int(sum(r["failed"] for r in results))
    out["closed_loop/trials"] = len(results)
    return out


CSV_FIELDS = ("payload_g", "speed", "seed", "rmse", "max_err", "att_rmse", "joint_rmse", "effort_force",
              "effort_torque", "failed", "failure", "t_fail", "t_attach", "t_detach", "sigma_hat_final", "wall_s")


def write_outputs(results, metrics, cfg, out_dir: Path, method: str) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    with open(out_dir / "closed_loop_trials.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(CSV_FIELDS)
        for r in results:
            w.writerow([r[k] for k in CSV_FIELDS])
    (out_dir / "closed_loop_table.md").write_text(table2_markdown(metrics, method, cfg.payloads_g, cfg.speeds))
    write_metrics_json(out_dir / "metrics.json", metrics)
    if cfg.plots:
        from aermani.eval.plots import plot_mission, plot_tracking_error

        for r in results:
            if "log" in r:
                name = cell_name(r["payload_g"], r["speed"])
                plot_mission(r["log"], out_dir / "plots" / f"{name}_path.png", title=f"{method} {name}")
                plot_tracking_error(r["log"], out_dir / "plots" / f"{name}_error.png", title=f"{method} {name}")


def config_dict(cfg: ClosedLoopConfig) -> dict:
    return asdict(cfg)
