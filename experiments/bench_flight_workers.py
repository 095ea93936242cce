"""Table II wall time with the flights in worker processes against the serial run, interleaved in the same process:
each repeat flies the whole protocol once with eval.workers=1 and once with eval.workers=N, and checks that the two
give the same per-trial results (every field but wall_s) and the same metrics (but wall and latency).

    python -m experiments.bench_flight_workers [--workers 2] [--repeats 3] [--ckpt <run>/predictor] [overrides...]
    python -m experiments.bench_flight_workers eval.trials=2 mission.truncate_after=grasp

Overrides are evaluate.py's (conf/eval.yaml with eval=closed_loop). Prints the median wall per setting, the ratio
serial / parallel, the load average, and one JSON line.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

from aermani.eval.closed_loop import CSV_FIELDS, run_closed_loop

from .bench_closed_loop import ROOT, compose_closed_loop

MEASURED = ("closed_loop/wall_s", "closed_loop/latency_ms_p50", "closed_loop/latency_ms_p99")


def fly(cfg: dict, ckpt: str | None, workers: int) -> tuple[float, list, dict]:
    """(wall, per-trial rows without wall_s, metrics) of one run of the protocol."""
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        m = run_closed_loop({**cfg, "workers": workers, "plots": False, "progress": False}, predictor=ckpt,
                            out_dir=out)
        wall = time.perf_counter() - t0
        with open(Path(out) / "closed_loop_trials.csv", newline="") as f:
            rows = [[v for k, v in zip(CSV_FIELDS, r) if k != "wall_s"] for r in csv.reader(f)]
    return wall, rows, m


def same_metrics(a: dict, b: dict) -> bool:
    return all(a[k] == b[k] or (math.isnan(a[k]) and math.isnan(b[k])) for k in a if k not in MEASURED)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--ckpt", default=None, help="a run's predictor flown beside the controller (default: none)")
    ap.add_argument("overrides", nargs="*")
    a = ap.parse_args()
    if a.workers < 2 or a.repeats < 1:
        raise SystemExit(f"--workers must be >= 2 and --repeats >= 1, got {a.workers}, {a.repeats}")
    cfg = compose_closed_loop(a.overrides)
    load0 = os.getloadavg()[0]
    walls: dict[int, list[float]] = {1: [], a.workers: []}
    identical = True
    for _ in range(a.repeats):
        runs = {w: fly(cfg, a.ckpt, w) for w in (1, a.workers)}
        for w, (wall, _, _) in runs.items():
            walls[w].append(wall)
        (_, rows1, m1), (_, rows_n, m_n) = runs[1], runs[a.workers]
        identical &= rows1 == rows_n and same_metrics(m1, m_n)
    med = {w: statistics.median(v) for w, v in walls.items()}
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                            text=True).stdout.strip()
    flights = len(cfg["payloads_g"]) * len(cfg["speeds"]) * int(cfg["trials"])
    print(f"{flights} flights, predictor {a.ckpt or 'none'}, overrides {a.overrides}, {a.repeats} repeats, commit "
          f"{commit}, {os.cpu_count()} CPUs, load average {load0:.1f} at start, {os.getloadavg()[0]:.1f} at end")
    for w, v in walls.items():
        print(f"workers={w}: median {med[w]:.1f} s  (runs {', '.join(f'{x:.1f}' for x in v)})")
    print(f"serial / {a.workers} workers: {med[1] / med[a.workers]:.2f}x; results identical: {identical}")
    print(json.dumps({"bench": "flight_workers", "flights": flights, "workers": a.workers, "repeats": a.repeats,
                      "median_s_serial": round(med[1], 2), "median_s_parallel": round(med[a.workers], 2),
                      "ratio": round(med[1] / med[a.workers], 2), "identical": identical, "commit": commit,
                      "overrides": a.overrides, "ckpt": a.ckpt}))


if __name__ == "__main__":
    main()
