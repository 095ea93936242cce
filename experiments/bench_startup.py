"""What one short train.py / evaluate.py process costs on the NanoBench logs (the real-data benchmark runs hundreds):
the same commands under two source trees, alternated, CPU time (user + system of the child) and wall per run,
medians and ratios from the same run.

    python -m experiments.bench_startup --data <NanoBench release> --baseline <a worktree of the old code> \\
        [--repeats 5]

The candidate is this checkout's src/. Each tree trains an MLP for 50 steps once (its own data cache, both under
one temporary root), then each command runs --repeats times per tree: train.py (the MLP, 50 steps) and
evaluate.py eval=open_loop on that MLP (logger=csv, as the benchmark plans run them).
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from . import ROOT


def _run(tree: Path, args: list[str], root: Path) -> tuple[float, float]:
    """(CPU s, wall s) of one child process running ``python <args>`` with ``tree``/src first on the path."""
    env = {**os.environ, "PYTHONPATH": str(tree / "src"), "OMP_NUM_THREADS": "1", "WANDB_MODE": "offline",
           "WANDB_SILENT": "true", "AERMANI_ROOT": str(root)}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run([sys.executable, *args], cwd=tree, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode:
        sys.exit(f"{tree}: {' '.join(args[:2])} failed:\n{done.stderr[-2000:]}")
    return after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime, wall


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.bench_startup", description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="a folder of NanoBench logs")
    ap.add_argument("--baseline", type=Path, required=True, help="a checkout of the code to compare against")
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args(argv)
    if not (a.baseline / "src" / "aermani").is_dir():
        ap.error(f"--baseline {a.baseline}: not a checkout of aermani (no src/aermani under it)")
    if a.repeats < 1:
        ap.error(f"--repeats {a.repeats}: must be >= 1")
    data = ("data=nanobench", f"data.path={a.data.absolute()}", "data.split=path")
    trees = {"baseline": a.baseline.absolute(), "candidate": ROOT}
    print(f"# {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at start; baseline {trees['baseline']}, "
          f"candidate {ROOT}; {a.repeats} repeats, alternated", flush=True)
    tmp = Path(tempfile.mkdtemp(prefix="bench_startup-"))
    train = ("train.py", "model=mlp", *data, "trainer.max_steps=50", "trainer.val_check_interval=25", "threads=1",
             "logger=csv")
    commands = {}
    for name, tree in trees.items():
        folder = tmp / name / "train"
        _run(tree, [*train, f"hydra.run.dir={folder}"], tmp / name)  # the checkpoint, and a warm data cache
        commands[name] = {
            "train.py (MLP, 50 steps)": [*train, f"hydra.run.dir={tmp / name / 'train-{i}'}"],
            "evaluate.py eval=open_loop": ["evaluate.py", "eval=open_loop", f"ckpt_path={folder / 'predictor'}", *data,
                                           "eval.n_samples=16", "eval.window_stride=20", "logger=csv",
                                           f"hydra.run.dir={tmp / name / 'open_loop-{i}'}"]}
    for what in commands["baseline"]:
        cpu = {n: [] for n in trees}
        wall = {n: [] for n in trees}
        for i in range(a.repeats):
            for name, tree in trees.items():
                c, w = _run(tree, [w.replace("{i}", str(i)) for w in commands[name][what]], tmp / name)
                cpu[name].append(c)
                wall[name].append(w)
        med = {n: (statistics.median(cpu[n]), statistics.median(wall[n])) for n in trees}
        print(f"{what}: baseline {med['baseline'][0]:.2f} s CPU / {med['baseline'][1]:.2f} s wall, candidate "
              f"{med['candidate'][0]:.2f} / {med['candidate'][1]:.2f}: {med['baseline'][0] / med['candidate'][0]:.2f}x "
              f"CPU, {med['baseline'][1] / med['candidate'][1]:.2f}x wall (medians)", flush=True)
    print(f"# load average {os.getloadavg()[0]:.1f} at end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
