"""Real-time factor of the closed-loop simulator: PID at 100 Hz on 400 Hz physics, one process, one core.

Flight: 5 s hover, then a figure-eight (peak 1.5 m/s) with smooth arm motion, a 300 g grasp at 20 s and release at
40 s; default effects (drag, downwash, ground effect, sensor noise) plus wind. Timed: measure + PID + set_command +
step, i.e. everything a data-collection loop does except logging.

    python -m experiments.bench_sim [--sim-s 60] [--repeats 3] [--out FILE]
    python -m experiments.bench_sim data.physics_hz=800 sim.effects.wind=false data.seed=1

Arguments after the options are Hydra overrides of train.py's config, as for data collection: the simulator is the
sim group, the rates data.physics_hz / data.control_hz, the PID data.pid, the seed data.seed. The flight has wind
on (sim.effects.wind=true comes before the overrides, so one can turn it off). Prints a table and one JSON line per
repeat plus the median (the "bench": "sim_rtf" lines). rtf = simulated / wall seconds; rtf_cpu = simulated /
process CPU seconds (the single-core figure on a shared, loaded machine).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import sys
import time

import numpy as np

from aermani.control.pid import PIDCascade
from aermani.conventions import check_rate_divides
from aermani.data.generate import build_cfg
from aermani.data.sim_source import with_sim_params
from aermani.sim.params import SimParams
from aermani.sim.vehicle import AerialManipulatorSim


def reference(t: float):
    """Hover for 5 s, then a lemniscate (a = 1.5 m, peak speed 1.5 m/s) at z = 1.5 m with arm motion."""
    a, z, speed = 1.5, 1.5, 1.5
    w = speed / (a * math.sqrt(2.0))
    tt = max(0.0, t - 5.0)
    on = 1.0 if t > 5.0 else 0.0
    s, c, s2, c2 = math.sin(w * tt), math.cos(w * tt), math.sin(2 * w * tt), math.cos(2 * w * tt)
    chi = np.array([a * s, a * s2, z, 0, 0, 0, 0.5 * math.sin(0.4 * t), 1.2 + 0.3 * math.cos(0.3 * t)])
    chi_dot = np.array([on * a * w * c, on * 2 * a * w * c2, 0, 0, 0, 0, 0.2 * math.cos(0.4 * t),
                        -0.09 * math.sin(0.3 * t)])
    chi_ddot = np.array([-on * a * w * w * s, -on * 4 * a * w * w * s2, 0, 0, 0, 0, -0.08 * math.sin(0.4 * t),
                         -0.027 * math.cos(0.3 * t)])
    return chi, chi_dot, chi_ddot


FLIGHT = ["sim.effects.wind=true"]  # the benchmark's flight; the user's overrides come after it


def flight_config(overrides: list[str]) -> dict:
    """train.py's resolved data config under the overrides, its sim parameters complete (physics_hz the data's)."""
    c = with_sim_params(build_cfg([*FLIGHT, *overrides]))
    check_rate_divides(float(c["physics_hz"]), float(c["control_hz"]), "data.physics_hz", "data.control_hz")
    return c


def run_once(sim_s: float, c: dict) -> dict:
    physics_hz, control_hz = float(c["physics_hz"]), float(c["control_hz"])
    n_sub = check_rate_divides(physics_hz, control_hz, "physics_hz", "control_hz")
    sim = AerialManipulatorSim(SimParams.from_dict(c["sim"]), seed=int(c["seed"]))
    pid = PIDCascade(**c["pid"])
    sim.reset(reference(0.0)[0])
    dt = 1.0 / control_hz
    n = int(round(sim_s * control_hz))
    err2 = 0.0
    t0, c0 = time.perf_counter(), time.process_time()
    for k in range(n):
        t = k * dt
        if k == int(20 * control_hz):
            sim.attach_payload(0.3)
        elif k == int(40 * control_hz):
            sim.release_payload()
        ref = reference(t)
        chi, chi_dot = sim.measure()
        sim.set_command(pid.command(chi, chi_dot, *ref, dt))
        sim.step(n_sub)
        err2 += float(np.sum((chi[:3] - ref[0][:3]) ** 2))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    chi, _ = sim.true_state()
    sim.close()
    return {
        "bench": "sim_rtf", "controller": "pid", "control_hz": control_hz, "physics_hz": physics_hz,
        "rtf": round(sim_s / wall, 2), "sim_s": sim_s, "wall_s": round(wall, 3),
        "rtf_cpu": round(sim_s / cpu, 2), "cpu_s": round(cpu, 3),
        "pos_rmse_m": round(math.sqrt(err2 / n), 4), "final_z": round(float(chi[2]), 3),
    }


def python_speed_probe() -> float:
    """CPU seconds for a fixed 3M-iteration pure-Python loop: lets readers normalize RTFs across machines/loads."""
    c0, acc = time.process_time(), 0
    for i in range(3_000_000):
        acc += i * i
    return round(time.process_time() - c0, 3)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sim-s", type=float, default=60.0, help="simulated seconds per repeat")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=None, help="also append the JSON lines to this file")
    ap.add_argument("overrides", nargs="*", help="Hydra overrides of train.py's config, e.g. data.physics_hz=800")
    args = ap.parse_args()
    if args.sim_s <= 0 or args.repeats < 1:
        ap.error(f"--sim-s must be > 0 and --repeats >= 1, got {args.sim_s} and {args.repeats}")
    try:
        c = flight_config(args.overrides)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    rows = [run_once(args.sim_s, c) for _ in range(args.repeats)]
    probe = python_speed_probe()
    print(f"{'repeat':>6} {'sim_s':>7} {'wall_s':>8} {'rtf':>7} {'cpu_s':>8} {'rtf_cpu':>8} {'pos_rmse_m':>11}")
    for i, r in enumerate(rows):
        print(f"{i:>6} {r['sim_s']:>7.1f} {r['wall_s']:>8.3f} {r['rtf']:>7.1f} {r['cpu_s']:>8.3f} {r['rtf_cpu']:>8.1f}"
              f" {r['pos_rmse_m']:>11.4f}")
    med = statistics.median(r["rtf"] for r in rows)
    med_cpu = statistics.median(r["rtf_cpu"] for r in rows)
    cpu_name = platform.processor() or platform.machine()
    print(f"median real-time factor: {med:.1f}x wall, {med_cpu:.1f}x per CPU-second  ({cpu_name}, "
          f"{os.cpu_count()} cpus visible, single process, load {os.getloadavg()[0]:.1f}; "
          f"python probe {probe:.3f} CPU s)")
    for r in rows:
        print(json.dumps(r))
    summary = dict(rows[0], rtf=med, wall_s=round(statistics.median(r["wall_s"] for r in rows), 3),
                   rtf_cpu=med_cpu, cpu_s=round(statistics.median(r["cpu_s"] for r in rows), 3),
                   repeats=len(rows), stat="median", overrides=args.overrides, python_probe_cpu_s=probe,
                   loadavg_1min=round(os.getloadavg()[0], 2))
    lines = [json.dumps(r) for r in rows] + [json.dumps(summary)]
    print(lines[-1])
    if args.out:
        with open(args.out, "a") as f:
            f.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
