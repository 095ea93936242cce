"""Fly the data-collection flights in the simulator (paper, "Data Collection" / "Model Validation").

Training set: one flight per payload condition (``payloads_g``, default 0/200/400 g) of ``flight_s``
(300 s) each. A PID cascade (control.pid) at ``control_hz`` tracks a seeded random smooth reference
(control.trajectories.RandomSinusoidTrajectory); the physics runs at ``physics_hz`` with the command
zero-order held; every ``control_hz/log_hz``-th control step is logged: the *measured* chi, chi_dot
(sensor noise as configured in the sim parameters), the command tau, plus ground truth and reference
for analysis (chi_ddot_true / H_true: central difference of the true chi_dot, per segment).

Pick-and-drop: each flight starts without payload; after ``events.first_s`` (uniform range) the
payload of its condition is attached at the gripper, held for ``events.hold_s`` (uniform range),
released, left off for another ``hold_s``, and so on. The 0 g condition draws the same kind of
schedule but attaches nothing (attaching a massless body is meaningless in PyBullet, where mass 0
means static): its ``attached`` flag stays False and the schedule is recorded in meta.

Start: every flight starts airborne at rest in hover at (0, 0, 1 m), yaw 0, arm tucked (0, 90 deg);
the reference blends smoothly from that pose into its motion over ``trajectory.blend_s`` (no
take-off from the ground: ground effect is exercised when the reference flies low, z >= 0.8 m).

Validation flight: the deterministic lemniscate (figure-eight with altitude, yaw and arm motion),
``validation.payload_g`` (100 g) attached for the whole flight, ``validation.duration_s`` long.

Flights (optionally split into ``chunks_per_flight`` independent sub-flights, each restarting from
hover, to balance the work) run in a process pool of ``processes`` workers. Every job is seeded from
(seed, flight, chunk) alone, so the result does not depend on the number of processes.
A flight that leaves the flyable envelope (NaN, z < 0.05 m, tilt > 80 deg) raises RuntimeError.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time

import numpy as np

from aermani import console
from aermani.data import excitation
from aermani.data.labels import differentiate, residual_labels
from aermani.vehicle import arm_vehicle
from aermani.worker_watchdog import exit_with_parent

# This module serves the simulated arm only (it flies that vehicle): its widths and Mbar are that vehicle's.
CHI_DIM = arm_vehicle().chi_dim
MBAR = arm_vehicle().mbar_array

FAMILY = {"random": 0, "lemniscate": 1, "hover": 2}
DEG = np.pi / 180.0


def event_schedule(rng: np.random.Generator, duration_s: float, first_s, hold_s) -> list[tuple[float, str]]:
    """Alternating [(t, "attach"), (t, "release"), ...] inside [0, duration_s)."""
    out, t, action = [], float(rng.uniform(*first_s)), "attach"
    while t < duration_s:
        out.append((round(t, 6), action))
        t += float(rng.uniform(*hold_s))
        action = "release" if action == "attach" else "attach"
    return out


def _jobs(c: dict) -> list[dict]:
    """Plain-data job descriptions (picklable), in a fixed order."""
    jobs = []
    k = excitation.sub_flights(c)
    chunk_s = float(c["flight_s"]) / k
    ev = c["events"]
    for f, grams in enumerate(c["payloads_g"]):
        for ch in range(k):
            ss = np.random.SeedSequence([int(c["seed"]), f, ch])
            traj_seed, ev_seed, sim_seed = (int(x) for x in ss.generate_state(3))
            events = (event_schedule(np.random.default_rng(ev_seed), chunk_s, ev["first_s"], ev["hold_s"])
                      if ev["enabled"] else [])
            tcfg = dict(c["trajectory"])
            jobs.append({"split": "train", "flight": f, "chunk": ch, "t0": ch * chunk_s, "duration_s": chunk_s,
                         "payload_kg": float(grams) / 1000.0, "attach_all": False, "events": events,
                         "traj_kind": tcfg.pop("kind", "random"), "traj_kwargs": tcfg, "traj_seed": traj_seed,
                         "sim_seed": sim_seed})
            if c["collection"] == "excite":
                jobs[-1].update(excitation.mode_job(c, f, ch))
    v = c["validation"]
    if float(v["duration_s"]) > 0:
        tcfg = dict(v.get("trajectory") or {"kind": "lemniscate"})
        sim_seed = int(np.random.SeedSequence([int(c["seed"]), 10_000]).generate_state(1)[0])
        jobs.append({"split": "validation", "flight": 0, "chunk": 0, "t0": 0.0, "duration_s": float(v["duration_s"]),
                     "payload_kg": float(v["payload_g"]) / 1000.0, "attach_all": True, "events": [],
                     "traj_kind": tcfg.pop("kind", "lemniscate"), "traj_kwargs": tcfg, "traj_seed": 0,
                     "sim_seed": sim_seed})
    return jobs


def fly(job: dict, c: dict, controller=None, outcome: dict | None = None) -> dict:
    """Run one (sub-)flight; returns per-sample arrays (no labels/segments yet).

    ``controller(job, c, params, dt_c) -> (command, inner)`` replaces the job's own (``_controller``): the on-policy
    flights' learned closed loop (eval/onpolicy_flights.py). ``outcome``, when given, is filled with how the flight
    ended, and a flight that leaves the envelope (checked at every logged sample), commands a non-finite tau or
    crashes the physics ends there, its log cut ``outcome["drop_s"]`` before the failure, instead of raising."""
    from aermani.control.trajectories import build_trajectory
    from aermani.sim.params import SimParams
    from aermani.sim.vehicle import AerialManipulatorSim

    params = SimParams.from_dict(c["sim"])
    traj = build_trajectory(job["traj_kind"], job["traj_seed"], **job["traj_kwargs"])
    n_sub = int(round(float(c["physics_hz"]) / float(c["control_hz"])))
    k_log = int(round(float(c["control_hz"]) / float(c["log_hz"])))
    dt_c = 1.0 / float(c["control_hz"])
    n_ctrl = int(round(job["duration_s"] * float(c["control_hz"])))
    n_log = logged_samples(job, c)

    log = {k: np.zeros((n_log, CHI_DIM)) for k in ("chi", "chi_dot", "tau", "chi_true", "chi_dot_true",
                                                   "chi_d", "chi_dot_d", "chi_ddot_d")}
    log.update(t=np.zeros(n_log), payload_mass=np.zeros(n_log), attached=np.zeros(n_log, bool),
               motor_thrusts=np.zeros((n_log, 4)), ee_pos=np.zeros((n_log, 3)))
    sim = AerialManipulatorSim(params, seed=job["sim_seed"], gui=False)
    failure, i, j = None, 0, -1
    try:
        chi0, _, _ = traj(0.0)
        sim.reset(chi0)
        command, inner = (controller or _controller)(job, c, params, dt_c)
        push = excitation.signal(job, c, n_ctrl)  # input excitation on top of the command (collection excite)
        if job["attach_all"] and job["payload_kg"] > 0:
            sim.attach_payload(job["payload_kg"])
        events, e = list(job["events"]), 0
        ref = traj.evaluate(np.arange(n_ctrl) * dt_c)  # the whole reference at once (vectorized)
        for i in range(n_ctrl):
            t = i * dt_c
            while e < len(events) and events[e][0] <= t + 1e-9:
                # An event may name its own mass (benchmark flights); else the flight's condition.
                mass = float(events[e][2]) if len(events[e]) > 2 else job["payload_kg"]
                if mass > 0:  # 0 g condition: schedule kept, nothing attached
                    if events[e][1] == "attach":
                        sim.attach_payload(mass)
                    else:
                        sim.release_payload()
                e += 1
            chi, chi_dot = sim.measure()
            chi_d, chi_dot_d, chi_ddot_d = ref[0][i], ref[1][i], ref[2][i]
            tau = np.asarray(command(chi, chi_dot, chi_d, chi_dot_d, chi_ddot_d), dtype=np.float64)
            if push is not None:
                tau = tau + push[i]
            if outcome is not None and not np.all(np.isfinite(tau)):
                failure = (t, "non-finite command")
                break
            if i % k_log == 0:
                j = i // k_log
                ct, cdt = sim.true_state()
                if outcome is not None:
                    reason = _envelope_failure(ct[None])
                    if reason:
                        failure = (t, reason)
                        break
                elif j % 50 == 0:  # cheap periodic check; the whole log is checked at the end
                    _check_envelope(ct[None], job, t)
                log["t"][j] = job["t0"] + t
                log["chi"][j], log["chi_dot"][j], log["tau"][j] = chi, chi_dot, tau
                log["chi_true"][j], log["chi_dot_true"][j] = ct, cdt
                log["chi_d"][j], log["chi_dot_d"][j], log["chi_ddot_d"][j] = chi_d, chi_dot_d, chi_ddot_d
                log["payload_mass"][j] = sim.payload_mass
                log["attached"][j] = sim.payload_attached
                log["motor_thrusts"][j] = sim.motor_thrusts
                log["ee_pos"][j] = sim.end_effector_position()
            if inner is None:
                sim.set_command(tau)
                sim.step(n_sub)
            else:  # the ASMC's attitude and joint rows at the physics rate; the label takes the mean command
                applied = _fly_inner(sim, inner, tau, n_sub, (chi_d, chi_dot_d, chi_ddot_d),
                                     None if push is None else push[i])
                if i % k_log == 0:
                    log["tau"][i // k_log] = applied
    except Exception as exc:  # a crashing physics step fails a flight that reports its outcome
        if outcome is None:
            raise
        failure = (i * dt_c, f"exception:{type(exc).__name__}:{exc}"[:200])
    finally:
        sim.close()
    if outcome is not None:
        log = _cut(log, failure, j, float(outcome.get("drop_s", 0.0)) * float(c["log_hz"]), outcome)
    _check_envelope(log["chi_true"], job, job["duration_s"])
    n = len(log["t"])
    log["condition_mass"] = np.full(n, job["payload_kg"])
    log["trajectory_family"] = np.full(n, FAMILY.get(job["traj_kind"], -1), dtype=np.int64)
    return log


def logged_samples(job: dict, c: dict) -> int:
    """How many samples at log_hz flight ``job`` logs: every control_hz/log_hz-th control step."""
    k_log = int(round(float(c["control_hz"]) / float(c["log_hz"])))
    return (int(round(job["duration_s"] * float(c["control_hz"]))) + k_log - 1) // k_log


def _segments(n: int, c: dict) -> int:
    """How many segments add_labels cuts n samples into (a short remainder joins the last)."""
    return max(1, n // max(1, int(round(float(c["segment_s"]) * float(c["log_hz"])))))


def segment_starts(jobs: list[dict], c: dict) -> list[int]:
    """Each job's first segment id: the training flights number their segments on from one another in job order, the
    validation flights theirs from 0 (known before any flight is flown, so a worker labels its own flight)."""
    out, nxt = [], {"train": 0, "validation": 0}
    for job in jobs:
        out.append(nxt[job["split"]])
        nxt[job["split"]] += _segments(logged_samples(job, c), c)
    return out


def _cut(log: dict, failure, j_fail: int, drop: float, outcome: dict) -> dict:
    """The log of a flight that reports its outcome: whole when it did not fail, else its samples before
    ``drop`` samples ahead of the failing one (the failing sample j_fail itself is never kept)."""
    n = len(log["t"]) if failure is None else max(0, j_fail - int(round(drop)))
    outcome.update(failed=failure is not None, t_fail=None if failure is None else float(failure[0]),
                   failure="" if failure is None else failure[1], kept_samples=n)
    return {k: v[:n] for k, v in log.items()}


def _controller(job: dict, c: dict, params, dt_c: float):
    """(command, inner) for the flight. command(chi, chi_dot, chi_d, chi_dot_d, chi_ddot_d) -> tau once per control
    step. The data-collection PID cascade holds it until the next step (inner None). Job controller "asmc"
    (benchmark flights only) is the closed loop's adaptive sliding-mode controller at the data control rate with
    H_hat = the nominal first-principles prior (job prior "nominal") or 0 ("zero"), and, as in the closed loop,
    its attitude and joint rows re-evaluated at every physics step by inner(chi, chi_dot, reference, tau) -> tau
    (eq. (10) at 100 Hz alone limit-cycles the arm and attitude rows, commands far outside any training flight)."""
    if job.get("controller", "pid") == "pid":
        from aermani.control.pid import PIDCascade

        pid = PIDCascade(**excitation.pid_kwargs(c["pid"], job.get("pid_scale")))
        pid.reset()
        return (lambda *ref_state: pid.command(*ref_state, dt_c)), None
    from aermani.control.nominal import NominalResidual

    prior = NominalResidual(params) if job.get("prior", "nominal") == "nominal" else None
    return asmc_controller(c, params, job.get("asmc", {}),
                           lambda chi, chi_dot, chi_ddot_d, tau_held: None if prior is None else prior(chi, chi_ddot_d))


def asmc_controller(c: dict, params, asmc_cfg: dict, h_source):
    """(command, inner) of the closed loop's ASMC at the data control rate, its attitude and joint rows refreshed by
    inner at every physics step. ``h_source(chi, chi_dot, chi_ddot_d, tau_held) -> H_hat`` once per control step
    (tau_held: the command held on the vehicle until then, the closed loop's predictor frame input); the inner
    rows hold that H_hat."""
    from aermani.control.asmc import AdaptiveSlidingModeController

    asmc = AdaptiveSlidingModeController({**asmc_cfg, "control_hz": float(c["control_hz"])}, params)
    h_hat, held = [None], [np.zeros(CHI_DIM)]

    def command(chi, chi_dot, chi_d, chi_dot_d, chi_ddot_d):
        h_hat[0] = h_source(chi, chi_dot, chi_ddot_d, held[0])
        held[0] = asmc.command(chi, chi_dot, chi_d, chi_dot_d, chi_ddot_d, h_hat=h_hat[0])
        return held[0]

    def inner(chi, chi_dot, reference, tau):
        tau = tau.copy()
        tau[3:6] = asmc.attitude_rows(chi, chi_dot, h_hat=h_hat[0])
        tau[6:] = asmc.joint_rows(chi, chi_dot, *reference, h_hat=h_hat[0])
        held[0] = tau
        return tau

    return command, inner


def _fly_inner(sim, inner, tau: np.ndarray, n_sub: int, reference, push=None) -> np.ndarray:
    """n_sub physics steps, the inner rows refreshed from a fresh measurement before each but the first (the
    control step's own command; ``push``, the control step's excitation, added to the refreshed rows too). Returns
    the mean applied command over the interval."""
    total = np.zeros_like(tau)
    for s in range(n_sub):
        if s:
            chi, chi_dot = sim.measure()
            tau = inner(chi, chi_dot, reference, tau)
            if push is not None:
                tau[3:] += push[3:]
        sim.set_command(tau)
        sim.step(1)
        total += tau
    return total / n_sub


def _outside_envelope(chi_true: np.ndarray) -> np.ndarray:
    """(n,) bool: the rows of chi_true (n, 8) that are NaN, below 5 cm or tilted beyond 80 deg."""
    return ~np.isfinite(chi_true).all(1) | (chi_true[:, 2] < 0.05) | (np.abs(chi_true[:, 3:5]).max(1) > 80 * DEG)


def _envelope_failure(chi_true: np.ndarray) -> str:
    """Why the first row of chi_true (n, 8) outside the envelope is outside ('' when none is)."""
    bad = _outside_envelope(chi_true)
    if not bad.any():
        return ""
    row = chi_true[int(np.flatnonzero(bad)[0])]
    return f"left the flight envelope (chi={np.round(row, 3).tolist()})"


def _check_envelope(chi_true: np.ndarray, job: dict, t: float) -> None:
    """chi_true (n, 8): raise if any row is NaN, below 5 cm or tilted beyond 80 deg."""
    bad = _outside_envelope(chi_true)
    if bad.any():
        row = chi_true[int(np.flatnonzero(bad)[0])]
        raise RuntimeError(f"{job['split']} flight {job['flight']} chunk {job['chunk']} left the flight envelope "
                           f"(checked at t={t:.2f} s; chi={np.round(row, 3).tolist()}); lower the trajectory "
                           f"ranges or check the PID gains")


def _run(args):
    job, c, spill = args
    t0, c0 = time.perf_counter(), time.process_time()
    out = fly(job, c)
    timing = (time.perf_counter() - t0, time.process_time() - c0)
    if spill is not None:
        out = _labelled_to_disk(out, job, c, *spill)
    return out, timing


def _labelled_to_disk(log: dict, job: dict, c: dict, folder: str, segment_start: int) -> dict:
    """Label the flight (its flight id, segments from ``segment_start``, H) and write each field to
    ``folder/<field>.npy``; returns {field: path}. The worker holds one flight, the parent none."""
    log["flight"] = np.full(len(log["t"]), job["flight"], dtype=np.int64)
    log = add_labels(log, c, segment_start)
    os.makedirs(folder)
    out = {}
    for k, a in log.items():
        out[k] = os.path.join(folder, f"{k}.npy")
        np.save(out[k], a, allow_pickle=False)
    return out


def run_jobs(jobs: list[dict], c: dict, spill: list | None = None) -> list[tuple[dict, float]]:
    """[(result, (wall s, cpu s))] per job, in job order: the flight's arrays, or with ``spill`` (one (folder,
    segment start) per job) the paths of its labelled fields written there."""
    spill = spill or [None] * len(jobs)
    procs = min(int(c["processes"]), len(jobs))
    # Longest jobs first so the pool finishes together; results are put back in job order.
    order = sorted(range(len(jobs)), key=lambda i: -jobs[i]["duration_s"])
    out = [None] * len(jobs)
    # The bar counts simulated seconds, so its ETA weighs a 5-minute flight as five 1-minute ones.
    with console.progress(sum(float(j["duration_s"]) for j in jobs), "flights", "sim s") as advance:
        if procs <= 1:
            for i in range(len(jobs)):
                out[i] = _run((jobs[i], c, spill[i]))
                advance(float(jobs[i]["duration_s"]))
            return out
        # Workers end with this process: a killed generation leaves no flights running on (aermani.worker_watchdog).
        with mp.get_context("spawn").Pool(procs, initializer=exit_with_parent, initargs=(os.getpid(),)) as pool:
            for i, r in pool.imap_unordered(_run_at, [(i, jobs[i], c, spill[i]) for i in order], chunksize=1):
                out[i] = r
                advance(float(jobs[i]["duration_s"]))
    return out


def _run_at(args):
    i, *rest = args
    return i, _run(tuple(rest))


def add_labels(log: dict, c: dict, segment_start: int) -> dict:
    """Segment ids (every ``segment_s``; a short remainder joins the last segment), H labels,
    analysis classes. Returns the arrays; segment ids start at ``segment_start``."""
    n = len(log["t"])
    seg_len = max(1, int(round(float(c["segment_s"]) * float(c["log_hz"]))))
    n_seg = max(1, n // seg_len)
    log["segment"] = segment_start + np.minimum(np.arange(n) // seg_len, n_seg - 1).astype(np.int64)
    d = c["derivative"]
    log["H"], log["chi_ddot"] = residual_labels(log["tau"], log["chi_dot"], log["segment"], 1.0 / float(c["log_hz"]),
                                                d["method"], d.get("window", 21), d.get("order", 3), mbar=MBAR)
    # Noise-free reference label: central difference of the *true* chi_dot at log_hz (cheaper than
    # querying sim.true_accel() every sample, and it is exactly what the labels estimate).
    log["chi_ddot_true"] = differentiate(log["chi_dot_true"], log["segment"], 1.0 / float(c["log_hz"]), "central")
    log["H_true"] = log["tau"] - MBAR * log["chi_ddot_true"]
    a1 = log["chi"][:, 6]
    log["arm_pose_class"] = np.where(a1 < -15 * DEG, 1, np.where(a1 > 15 * DEG, 2, 0)).astype(np.int64)
    v = np.linalg.norm(log["chi_dot_d"][:, :3], axis=1)
    log["speed_class"] = np.digitize(v, [0.5, 1.0]).astype(np.int64)
    return log


def generate(c: dict) -> tuple[list, list, dict]:
    """All flights of a resolved data config -> (train parts, validation parts, meta info): one dict of read-only
    memory-mapped arrays per flight, in job order (store.write_dataset concatenates them). Each worker labels its
    flight and writes it to a folder beside the dataset, so no process ever holds more than one flight."""
    import tempfile

    from aermani.data import config as dcfg

    jobs = _jobs(c)
    root = dcfg.resolve_root(c["root"])
    root.mkdir(parents=True, exist_ok=True)
    # Named like the dataset's own temp folders: a killed generation's is removed by store.remove_stale_tmp.
    with tempfile.TemporaryDirectory(prefix=f".tmp-{dcfg.cache_key(c)}-{os.getpid()}-flights-", dir=root) as tmp:
        spill = [(os.path.join(tmp, f"{i:04d}"), s) for i, s in enumerate(segment_starts(jobs, c))]
        t0 = time.perf_counter()
        results = run_jobs(jobs, c, spill)
        wall = time.perf_counter() - t0
        # Mapped before the folder goes: the maps keep the unlinked files readable until they are dropped.
        parts = [{k: np.load(f, mmap_mode="r", allow_pickle=False) for k, f in paths.items()} for paths, _ in results]
    train, val, info = [], [], []
    for job, part, (_, (job_wall, job_cpu)) in zip(jobs, parts, results):
        (train if job["split"] == "train" else val).append(part)
        info.append({k: job[k] for k in ("split", "flight", "chunk", "t0", "duration_s", "payload_kg", "events",
                                         "traj_kind", "traj_seed", "sim_seed")} | {"wall_s": job_wall, "cpu_s": job_cpu,
                                                                                  "samples": len(part["t"])}
                    | {k: job[k] for k in ("mode", "pid_scale", "excitation") if k in job})
    if not val:  # no validation flight: an empty split with the right trailing shapes
        val = [{k: v[:0] for k, v in train[0].items()}]
    return train, val, {"flights": info, "seeds": {"seed": int(c["seed"])}, "flights_wall_s": wall}
