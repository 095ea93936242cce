"""Time the default dataset generation: 3 x 5 min training flights + the 60 s validation flight.

    python -m experiments.bench_datagen                       # conf/data/sim.yaml defaults, 2 processes
    python -m experiments.bench_datagen data.processes=1 data.chunks_per_flight=2   # Hydra overrides of train.py

Generates into a temporary root (never the cache), prints a table and one JSON object per line:
{"bench": "datagen", "wall_s": ..., "flight_s": ..., "samples": ..., ...}
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time

from aermani.data.sources import load
from aermani.data.generate import build_cfg


def main(argv: list[str]) -> int:
    cfg = build_cfg(argv)
    with tempfile.TemporaryDirectory(prefix="aermani-bench-") as root:
        cfg["root"] = root
        t0 = time.perf_counter()
        ds = load(cfg)
        wall = time.perf_counter() - t0
        size = sum(os.path.getsize(os.path.join(ds.path, f)) for f in os.listdir(ds.path))
    m = ds.meta
    flights = m["flights"]
    sim_s = sum(f["duration_s"] for f in flights)
    samples = len(ds.train["t"]) + len(ds.validation["t"])
    print(f"{'job':<28}{'sim s':>8}{'wall s':>9}{'cpu s':>8}{'x real time (cpu)':>19}")
    for f in flights:
        name = f"{f['split']} {f['payload_kg'] * 1000:.0f} g chunk {f['chunk']}"
        rate = f["duration_s"] / f["cpu_s"]
        print(f"{name:<28}{f['duration_s']:>8.0f}{f['wall_s']:>9.1f}{f['cpu_s']:>8.1f}{rate:>19.1f}")
    cpu = sum(f["cpu_s"] for f in flights)
    procs = int(cfg.get("processes", 2))
    # Uncontended estimate: longest-first schedule of the per-job CPU times on `procs` cores.
    lanes = [0.0] * procs
    for f in sorted(flights, key=lambda f: -f["duration_s"]):
        lanes[lanes.index(min(lanes))] += f["cpu_s"]
    print(f"{'total (' + str(procs) + ' processes)':<28}{sim_s:>8.0f}{wall:>9.1f}{cpu:>8.1f}{sim_s / cpu:>19.1f}")
    print(f"flights {m['flights_wall_s']:.1f} s, labels+write+verify {wall - m['flights_wall_s']:.1f} s, "
          f"{samples} samples, {size / 1e6:.1f} MB on disk, load avg {os.getloadavg()[0]:.2f} on {os.cpu_count()} cpus")
    print(f"uncontended estimate of the flights on {procs} cores (per-job CPU time, longest first): {max(lanes):.1f} s")
    print(json.dumps({"bench": "datagen", "wall_s": round(wall, 2), "flight_s": sim_s, "samples": samples,
                      "flights_wall_s": round(m["flights_wall_s"], 2), "flights_cpu_s": round(cpu, 2),
                      "flights_uncontended_est_s": round(max(lanes), 2), "processes": procs,
                      "chunks_per_flight": cfg.get("chunks_per_flight", 1), "bytes": size,
                      "loadavg": round(os.getloadavg()[0], 2)}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
