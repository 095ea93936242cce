"""Time the default dataset generation: 3 x 5 min training flights + the 60 s validation flight.

    python -m experiments.bench_datagen                       # conf/data/sim.yaml defaults, 2 processes
    python -m experiments.bench_datagen data.processes=1 data.chunks_per_flight=2   # Hydra overrides of train.py

Generates into a temporary root (never the cache), prints a table and one JSON object per line:
{"bench": "datagen", "wall_s": ..., "flight_s": ..., "samples": ..., ...}

The protocol at k times its length (data.flight_s = k x 300 s; flights longer than --job-s flown as sub-flights),
each generation and training a child process under /usr/bin/time -v (peak resident set, CPU, wall), the trainings
interleaved over --repeats with medians and ratios to the first scale (experiments/results/bench_scale.txt):

    python -m experiments.bench_datagen --scales 1 10 100 --root outputs/scale --job-s 3000
    python -m experiments.bench_datagen --train 1 10 100 --root outputs/scale --steps 200 --repeats 2
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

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




# ------------------------------------------------------------------------------------------------ scale --
# `--scales` and `--train`: the paper's protocol at k times its length (data.flight_s = k x the default, every job at
# most --job-s long: longer flights are flown as data.chunks_per_flight sub-flights), each generation and each
# training a child process under /usr/bin/time -v, whose peak resident set it reports.
TIME_V = "/usr/bin/time"


def scale_overrides(scale: int, job_s: float) -> list[str]:
    """Hydra overrides of the protocol at `scale` times the paper's flight length (1: the defaults, untouched)."""
    from aermani.data.config import DataConfig

    if int(scale) < 1:
        raise ValueError(f"scale must be a whole number >= 1, got {scale}")
    if int(scale) == 1:
        return []
    flight_s = float(DataConfig().flight_s) * int(scale)
    chunks = max(1, math.ceil(flight_s / float(job_s)))
    return [f"data.flight_s={flight_s:g}"] + ([f"data.chunks_per_flight={chunks}"] if chunks > 1 else [])


def _timed_child(args: list[str]) -> dict:
    """Run `python -m experiments.bench_datagen --child ...` under /usr/bin/time -v: its last JSON line, plus the
    peak resident set of the largest process of its tree, user+system CPU and elapsed wall time."""
    cmd = [TIME_V, "-v", sys.executable, "-m", "experiments.bench_datagen", *args]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode:
        raise SystemExit(f"child failed ({p.returncode}): {' '.join(cmd)}\n{p.stderr[-3000:]}")
    out = json.loads([ln for ln in p.stdout.splitlines() if ln.startswith("{")][-1])
    tv = dict(ln.strip().rsplit(": ", 1) for ln in p.stderr.splitlines() if ln.startswith("\t") and ": " in ln)
    out["peak_rss_gib"] = round(int(tv["Maximum resident set size (kbytes)"]) / 2**20, 3)
    out["cpu_s"] = round(float(tv["User time (seconds)"]) + float(tv["System time (seconds)"]), 1)
    h, m, s = ([0.0] * 3 + [float(x) for x in tv["Elapsed (wall clock) time (h:mm:ss or m:ss)"].split(":")])[-3:]
    out["elapsed_s"] = round(3600 * h + 60 * m + s, 1)
    return out


def _child_generate(root: str, overrides: list[str]) -> None:
    cfg = build_cfg(overrides)
    cfg["root"], cfg["regenerate"] = root, True
    t0 = time.perf_counter()
    ds = load(cfg)
    wall = time.perf_counter() - t0
    m = ds.meta
    print(json.dumps({"wall_s": round(wall, 1), "flights_wall_s": round(m["flights_wall_s"], 1),
                      "flights_cpu_s": round(sum(f["cpu_s"] for f in m["flights"]), 1),
                      "sim_s": sum(f["duration_s"] for f in m["flights"]), "jobs": len(m["flights"]),
                      "samples": len(ds.train["t"]) + len(ds.validation["t"]), "key": m["cache_key"],
                      "bytes": sum(os.path.getsize(os.path.join(ds.path, f)) for f in os.listdir(ds.path))}))


class _StepClock:
    """(wall, process CPU) of the training steps after `warmup`, as Lightning runs them (data loading included)."""

    def __init__(self, warmup: int):
        import lightning as L

        class Clock(L.Callback):
            def on_train_batch_start(cb, trainer, *args):
                if trainer.global_step == warmup:
                    self.start = (time.perf_counter(), time.process_time())

            def on_train_batch_end(cb, trainer, *args):
                self.end = (time.perf_counter(), time.process_time())

        self.callback, self.start, self.end = Clock(), None, None

    def elapsed(self) -> tuple[float, float]:
        return self.end[0] - self.start[0], self.end[1] - self.start[1]


def _child_train(root: str, overrides: list[str], steps: int, warmup: int, model: str) -> None:
    import lightning as L
    import torch
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from aermani import console
    from aermani.config_files import CONF_DIR
    from aermani.data.datamodule import FlightDataModule
    from aermani.training.run import build_module

    console.setup()
    torch.set_num_threads(1)
    with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
        cfg = compose("train", overrides=[f"model={model}", *overrides, f"data.root={root}"])
    dm = FlightDataModule(OmegaConf.to_container(cfg.data, resolve=True),
                          {"history": int(cfg.window.history), "horizon": int(cfg.window.horizon)})
    t0 = time.perf_counter()
    dm.setup()
    setup_s = time.perf_counter() - t0
    clock = _StepClock(warmup)
    trainer = L.Trainer(accelerator="cpu", devices=1, max_steps=warmup + steps, logger=False,
                        enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False,
                        limit_val_batches=0, gradient_clip_val=1.0, callbacks=[clock.callback])
    trainer.fit(build_module(cfg, dm.spec), datamodule=dm)
    wall, cpu = clock.elapsed()
    print(json.dumps({"steps_per_s": round(steps / wall, 3), "cpu_ms_per_step": round(1e3 * cpu / steps, 2),
                      "setup_s": round(setup_s, 1), "train_windows": dm.num_train_windows, "data_key": dm.data_key,
                      "samples": len(dm.dataset.train["t"])}))


def _header(argv: list[str]) -> None:
    from experiments.provenance import git_commit, hardware

    print(f"# command:  python -m experiments.bench_datagen {' '.join(argv)}")
    print(f"# commit:   {git_commit(Path.cwd())}")
    print(f"# hardware: {hardware()}")
    print(f"# date:     {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")


def bench_scales(scales: list[int], root: str, job_s: float) -> list[dict]:
    rows = []
    for k in scales:
        r = _timed_child(["--child", "gen", "--root", root, *scale_overrides(k, job_s)])
        rows.append({"bench": "datagen_scale", "scale": k, "overrides": scale_overrides(k, job_s), **r,
                     "cpu_s_per_sim_min": round(r["cpu_s"] / (r["sim_s"] / 60), 3),
                     "loadavg": round(os.getloadavg()[0], 2)})
        print(json.dumps(rows[-1]), flush=True)
    scale_table(rows)
    return rows


def scale_table(rows: list[dict]) -> None:
    base = rows[0]
    print(f"\n{'scale':>5}{'jobs':>5}{'sim s':>9}{'samples':>10}{'wall s':>8}{'cpu s':>8}{'cpu/sim min':>12}"
          f"{'cpu vs first':>13}{'peak GiB':>9}{'GB disk':>8}")
    for r in rows:
        print(f"{r['scale']:>5}{r['jobs']:>5}{r['sim_s']:>9.0f}{r['samples']:>10}{r['elapsed_s']:>8.1f}{r['cpu_s']:>8.1f}"
              f"{r['cpu_s_per_sim_min']:>12.3f}{r['cpu_s'] / base['cpu_s']:>12.1f}x{r['peak_rss_gib']:>9.2f}"
              f"{r['bytes'] / 1e9:>8.2f}")


def project(rows: list[dict], scale: int, processes: int) -> dict:
    """PROJECTION, not a measurement: the protocol at `scale` from the largest measured scale's CPU seconds per
    simulated minute (linear in length), and its wall time on `processes` otherwise idle cores."""
    from aermani.data.config import DataConfig

    r = rows[-1]

    d = DataConfig()
    sim_s = len(d.payloads_g) * float(d.flight_s) * scale + float(d.validation.duration_s)
    cpu = r["cpu_s_per_sim_min"] * sim_s / 60
    out = {"bench": "datagen_scale_projection", "scale": scale, "from_scale": r["scale"], "sim_s": sim_s,
           "projected_cpu_s": round(cpu, 0), "projected_wall_s_idle": round(cpu / processes, 0),
           "projected_bytes": round(r["bytes"] * sim_s / r["sim_s"])}
    print(json.dumps(out))
    print(f"PROJECTION (not measured) of {scale}x from {r['scale']}x's {r['cpu_s_per_sim_min']:.3f} CPU s per "
          f"simulated minute: {out['projected_cpu_s']:.0f} CPU s, {out['projected_wall_s_idle'] / 60:.1f} min wall on "
          f"{processes} idle cores, {out['projected_bytes'] / 1e9:.1f} GB on disk")
    return out


def tile(root: str, scale_from: int, copies: int, job_s: float) -> dict:
    """NOT SIMULATED: write the training flights of the cached `scale_from` dataset `copies` times over (segment ids
    shifted per copy, the validation flight once) under the cache key of the protocol at scale_from x copies, so a
    training at that size can be timed where its generation does not fit; its meta says so (tiled_from)."""
    from aermani.data import config as dcfg
    from aermani.data import sim_source
    from aermani.data.store import base_meta, write_dataset

    src_cfg = build_cfg(scale_overrides(scale_from, job_s))
    src_cfg["root"] = root
    src = load(src_cfg)
    cfg = build_cfg(scale_overrides(scale_from * copies, job_s))
    cfg["root"] = root
    c = sim_source.with_sim_params(dcfg.resolve(cfg))
    nseg = int(src.train["segment"][-1]) + 1
    parts = [{**src.train, "segment": np.asarray(src.train["segment"]) + i * nseg} for i in range(copies)]
    meta = base_meta(c) | {"tiled_from": src.meta["cache_key"], "copies": copies, "flights": [],
                           "flights_wall_s": 0.0, "generation_wall_s": 0.0}
    t0 = time.perf_counter()
    path = write_dataset(dcfg.resolve_root(root) / dcfg.cache_key(c), parts, src.validation, meta, overwrite=True)
    out = {"bench": "tile", "from_key": src.meta["cache_key"], "key": dcfg.cache_key(c), "copies": copies,
           "samples": copies * len(src.train["t"]), "write_s": round(time.perf_counter() - t0, 1),
           "bytes": sum(os.path.getsize(os.path.join(path, f)) for f in os.listdir(path))}
    print(json.dumps(out))
    return out


def bench_train_scales(scales: list[int], root: str, job_s: float, steps: int, warmup: int, repeats: int,
                       model: str) -> list[dict]:
    runs = {k: [] for k in scales}
    for _ in range(repeats):  # interleaved: the machine's drift hits every scale alike
        for k in scales:
            r = _timed_child(["--child", "train", "--root", root, "--steps", str(steps), "--warmup", str(warmup),
                              "--model", model, *scale_overrides(k, job_s)])
            print(json.dumps({"bench": "train_scale_run", "scale": k, "model": model, "steps": steps,
                              "warmup": warmup, **r}), flush=True)
            runs[k].append(r)
    return train_table(runs, model, steps, warmup)


def train_table(runs: dict, model: str, steps: int, warmup: int) -> list[dict]:
    """Medians per scale of the runs {scale: [run]}, ratios to the first scale."""
    rows, base = [], None
    for k, v in runs.items():
        row = {"bench": "train_scale", "model": model, "scale": k, "steps": steps, "warmup": warmup,
               "repeats": len(v), "samples": v[0]["samples"], "train_windows": v[0]["train_windows"],
               "steps_per_s": statistics.median(r["steps_per_s"] for r in v),
               "cpu_ms_per_step": statistics.median(r["cpu_ms_per_step"] for r in v),
               "setup_s": statistics.median(r["setup_s"] for r in v),
               "peak_rss_gib": max(r["peak_rss_gib"] for r in v), "data_key": v[0]["data_key"]}
        base = base or row
        row["steps_per_s_vs_first"] = round(row["steps_per_s"] / base["steps_per_s"], 3)
        row["cpu_per_step_vs_first"] = round(row["cpu_ms_per_step"] / base["cpu_ms_per_step"], 3)
        rows.append(row)
        print(json.dumps(row), flush=True)
    print(f"\n{'scale':>5}{'samples':>10}{'windows':>10}{'steps/s':>9}{'vs first':>9}{'cpu ms/step':>12}"
          f"{'vs first':>9}{'setup s':>8}{'peak GiB':>9}")
    for r in rows:
        print(f"{r['scale']:>5}{r['samples']:>10}{r['train_windows']:>10}{r['steps_per_s']:>9.2f}"
              f"{r['steps_per_s_vs_first']:>8.3f}x{r['cpu_ms_per_step']:>12.1f}{r['cpu_per_step_vs_first']:>8.3f}x"
              f"{r['setup_s']:>8.1f}{r['peak_rss_gib']:>9.2f}")
    return rows


def summarize(logs: list[str], project_scale: int | None, steps: int, warmup: int) -> None:
    """The tables (and projection) again from the JSON lines earlier runs printed: runs cut short keep their rows
    (`steps`, `warmup`: those of runs whose lines do not state them)."""
    gen, runs, meta = [], {}, {}
    for path in logs:
        for ln in Path(path).read_text().splitlines():
            if not ln.startswith("{"):
                continue
            r = json.loads(ln)
            if r.get("bench") == "datagen_scale":
                gen.append(r)
            elif r.get("bench") == "train_scale_run":
                runs.setdefault(r["scale"], []).append(r)
                meta = {"model": r.get("model", "regime_diffusion"), "steps": r.get("steps", steps),
                        "warmup": r.get("warmup", warmup)}
    if gen:
        scale_table(gen)
        if project_scale:
            project(gen, project_scale, int(build_cfg([]).get("processes", 2)))
    if runs:
        train_table(dict(sorted(runs.items())), meta["model"], meta["steps"], meta["warmup"])


def scale_main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="experiments.bench_datagen")
    ap.add_argument("--scales", type=int, nargs="+", help="generate the protocol at these multiples of its length")
    ap.add_argument("--train", type=int, nargs="+", help="time training on the protocol at these multiples")
    ap.add_argument("--root", default="outputs/scale",
                    help="dataset root the scales are generated into and trained from")
    ap.add_argument("--job-s", type=float, default=3000.0, help="longest flight job [s] (longer: sub-flights)")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--warmup", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--model", default="regime_diffusion")
    ap.add_argument("--project", type=int, help="after --scales: project this scale from the largest measured")
    ap.add_argument("--tile", type=int, nargs=2, metavar=("FROM", "COPIES"),
                    help="NOT SIMULATED: the cached FROM-scale flights written COPIES times as the FROMxCOPIES set")
    ap.add_argument("--summarize", nargs="+", metavar="LOG", help="reprint the tables from earlier runs' output")
    ap.add_argument("--child", choices=("gen", "train"), help=argparse.SUPPRESS)
    ap.add_argument("overrides", nargs="*")
    a = ap.parse_args(argv)
    if a.child == "gen":
        _child_generate(a.root, a.overrides)
        return 0
    if a.child == "train":
        _child_train(a.root, a.overrides, a.steps, a.warmup, a.model)
        return 0
    bad = [k for k in [*(a.scales or []), *(a.train or []), *(a.tile or []), *([a.project] if a.project else [])]
           if k < 1]
    if bad:
        raise SystemExit(f"scales and copies must be whole numbers >= 1, got {bad}")
    if min(a.steps, a.repeats, a.warmup + 1) < 1 or a.job_s <= 0:
        raise SystemExit(f"--steps, --repeats >= 1, --warmup >= 0, --job-s > 0; got {a.steps}, {a.repeats}, "
                         f"{a.warmup}, {a.job_s}")
    _header(argv)
    if a.summarize:
        summarize(a.summarize, a.project, a.steps, a.warmup)
    if a.scales:
        rows = bench_scales(a.scales, a.root, a.job_s)
        if a.project:
            project(rows, a.project, int(build_cfg([]).get("processes", 2)))
    if a.tile:
        tile(a.root, *a.tile, a.job_s)
    if a.train:
        bench_train_scales(a.train, a.root, a.job_s, a.steps, a.warmup, a.repeats, a.model)
    print(f"# load avg at the end: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    argv = sys.argv[1:]
    sys.exit(scale_main(argv) if any(a.startswith("--") for a in argv) else main(argv))
