"""GP training: wall time to a validation score, the benchmark's path (q(u) in Cholesky form, Adam on everything,
gpytorch's ELBO) against another (by default conf/model/gp.yaml as shipped), in the same process, interleaved.

    python -m experiments.bench_gp [--steps old=6000 new=1500] [--eval-every 250] [--threads 1]
        [--set old model.optimizer.lr=0.03] [--set new model.config.variational=optimal]
        [--target 0.236 --old-steps-to-target 6000] [-- <overrides for both>]

Each path is `train.py model=gp` composed with its own overrides (old: the benchmark's GP, model.config.
variational=cholesky, train_path=reference, num_inducing=256 at its searched learning rate, 0.03; new:
conf/model/gp.yaml as shipped), built by the training run's
build_module, prepared by the training module's on_fit_start rule (prepare_windows windows) and trained by the bare
loop (bench_train's step: Adam, gradient clipping at 1.0) on the same seeded batch order. The paths alternate in
chunks of --eval-every steps (so machine noise hits both alike); after each chunk the path is scored by the training
module's own validation (validation_step over the held-out windows: val/rmse_norm of the mean of val_samples draws),
which is not counted in the training time.

Prints each path's score curve, the median seconds per step over its chunks (wall and process CPU), the steps and
time the new path needs to reach the old path's final score, and the ratio
old time to its final score / new time to the same score, both as (steps x median seconds per step) and as the
summed chunk walls; one JSON line per path and one for the ratio.

--target SCORE --old-steps-to-target N: the old path's score is not rerun to the end; it is SCORE, reached by the
old path at step N in a recorded run (experiments/results/learning_curves.md), and the old path runs its --steps only
to measure its seconds per step here; the new path stops at its first validation at or below SCORE. The ratio is
then N x old median seconds per step / (new steps to SCORE x new median), and the summed-wall ratio is left out.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import torch
from omegaconf import OmegaConf

from aermani import console
from aermani.data.datamodule import FlightDataModule
from aermani.training.run import build_module

OLD = ["model.config.variational=cholesky", "model.config.train_path=reference", "model.config.num_inducing=256",
       "model.optimizer.lr=0.03"]


def compose(overrides: list[str]):
    from pathlib import Path

    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    with initialize_config_dir(str(Path("conf").resolve()), version_base="1.3"):
        return hydra_compose("train", overrides=["model=gp", "paths.output_dir=/tmp/aermani_bench", *overrides])


class Path_:
    """One training path: its module, optimizer, batch stream and the record of its chunks."""

    def __init__(self, name: str, cfg, dm: FlightDataModule, seed: int):
        torch.manual_seed(seed)
        self.name, self.dm = name, dm
        self.module = build_module(cfg, dm.spec)
        self.module.normalizer = dm.normalizer
        frames, H = dm.prepare_subset(self.module.hparams.prepare_windows)
        self.module.model.prepare(frames, H, dm.num_train_windows)
        self.model = self.module.model
        self.opt = self.module.optimizer_factory(params=self.model.parameters())
        torch.manual_seed(seed)
        self.loader = iter(dm.train_dataloader())
        self.steps, self.curve, self.chunks = 0, [], []  # curve: (steps, score); chunks: (steps, wall, cpu)

    def batch(self) -> dict:
        try:
            return next(self.loader)
        except StopIteration:
            self.loader = iter(self.dm.train_dataloader())
            return next(self.loader)

    def train(self, n: int) -> None:
        self.model.train()
        batches = [self.batch() for _ in range(n)]  # the data pipeline stays out of the timed steps
        wall, cpu = time.perf_counter(), time.process_time()
        for b in batches:
            self.opt.zero_grad(set_to_none=True)
            loss = self.model.loss(b["frames"], b["H"])["loss"]
            loss.backward()
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), 1.0)  # as the Trainer does (gradient_clip_val)
            self.opt.step()
        self.chunks.append((n, time.perf_counter() - wall, time.process_time() - cpu))
        self.steps += n

    @torch.no_grad()
    def score(self) -> float:
        m = self.module
        m.eval()
        m.on_validation_epoch_start()
        for i, b in enumerate(self.dm.val_dataloader()):
            m.validation_step(b, i)
        value = float(m.val_err.compute().mean())
        self.curve.append((self.steps, value))
        return value

    def per_step(self) -> tuple[float, float]:
        """Median wall and CPU seconds per step over the chunks."""
        return (statistics.median(w / n for n, w, _ in self.chunks),
                statistics.median(c / n for n, _, c in self.chunks))

    def first_reaching(self, target: float) -> int | None:
        return next((s for s, v in self.curve if v <= target), None)

    def wall_until(self, steps: int) -> float:
        total, done = 0.0, 0
        for n, w, _ in self.chunks:
            if done >= steps:
                break
            total, done = total + w, done + n
        return total


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", nargs=2, default=["old=6000", "new=1500"], metavar="PATH=N")
    ap.add_argument("--eval-every", type=int, default=250)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", nargs=2, action="append", default=[], metavar=("PATH", "OVERRIDE"),
                    help="an override for one path only, e.g. --set new model.config.ngd_lr=0.05")
    ap.add_argument("--target", type=float, help="the old path's recorded score (with --old-steps-to-target)")
    ap.add_argument("--old-steps-to-target", type=int, help="the step at which the old path recorded --target")
    ap.add_argument("overrides", nargs="*", help="Hydra overrides for both paths, e.g. data.flight_s=60")
    a = ap.parse_args()
    budget = {k: int(v) for k, v in (s.split("=") for s in a.steps)}
    if sorted(budget) != ["new", "old"] or min(budget.values()) < 1 or a.eval_every < 1:
        raise SystemExit(f"--steps needs old=N new=N with N >= 1 and --eval-every >= 1; got {a.steps}, "
                         f"{a.eval_every}")
    if (a.target is None) != (a.old_steps_to_target is None) or (a.old_steps_to_target or 1) < 1:
        raise SystemExit(f"--target and --old-steps-to-target go together (steps >= 1); got {a.target}, "
                         f"{a.old_steps_to_target}")
    console.setup()
    torch.set_num_threads(a.threads)
    extra = {"old": list(OLD), "new": []}
    for path, override in a.set:
        if path not in extra:
            raise SystemExit(f"--set {path}: choose old or new")
        extra[path].append(override)
    cfgs = {p: compose([*a.overrides, *extra[p]]) for p in ("old", "new")}
    window = {"history": int(cfgs["old"].window.history), "horizon": int(cfgs["old"].window.horizon)}
    dm = FlightDataModule(OmegaConf.to_container(cfgs["old"].data, resolve=True), window)  # widths: the data's
    dm.setup()
    dm.val_windows = cfgs["old"].model.val_windows
    paths = {p: Path_(p, cfgs[p], dm, a.seed) for p in ("old", "new")}
    wall0 = time.perf_counter()
    load0 = os.getloadavg()
    def running(p: str) -> bool:
        path = paths[p]
        done = a.target is not None and p == "new" and path.curve and path.curve[-1][1] <= a.target
        return path.steps < budget[p] and not done

    while any(running(p) for p in paths):
        for p, path in paths.items():
            if running(p):
                path.train(min(a.eval_every, budget[p] - path.steps))
                v = path.score()
                print(f"{p:>4} step {path.steps:>5}: val/rmse_norm {v:.4f}  ({path.chunks[-1][1]:.1f} s wall)",
                      flush=True)
    old, new = paths["old"], paths["new"]
    target = old.curve[-1][1] if a.target is None else a.target
    old_steps = old.steps if a.target is None else a.old_steps_to_target
    reach = new.first_reaching(target)
    print(f"\nload average at start {load0[0]:.1f}, at end {os.getloadavg()[0]:.1f}; {a.threads} thread(s); "
          f"total wall {time.perf_counter() - wall0:.0f} s; overrides {a.overrides}, old {extra['old']}, "
          f"new {extra['new']}")
    rows = []
    for p, path in paths.items():
        w, c = path.per_step()
        rows.append({"bench": "gp_time_to_score", "path": p, "overrides": extra[p], "steps": path.steps,
                     "final_val_rmse_norm": round(path.curve[-1][1], 4), "best_val_rmse_norm":
                     round(min(v for _, v in path.curve), 4), "median_wall_s_per_step": round(w, 4),
                     "median_cpu_s_per_step": round(c, 4), "curve": [(s, round(v, 4)) for s, v in path.curve]})
        print(f"{p}: {path.steps} steps, final {rows[-1]['final_val_rmse_norm']}, median {w * 1e3:.0f} ms/step "
              f"wall, {c * 1e3:.0f} ms/step CPU")
    ow, oc = old.per_step()
    nw, nc = new.per_step()
    result = {"bench": "gp_time_to_score", "target_val_rmse_norm": round(target, 4), "old_steps": old_steps,
              "target_recorded": a.target is not None, "new_steps_to_target": reach}
    if reach is None:
        print(f"new path did not reach the old final score {target:.4f} in {new.steps} steps")
    else:
        result.update(ratio_median_wall=round(old_steps * ow / (reach * nw), 2),
                      ratio_median_cpu=round(old_steps * oc / (reach * nc), 2))
        summed = ""
        if a.target is None:
            result["ratio_summed_wall"] = round(old.wall_until(old.steps) / new.wall_until(reach), 2)
            summed = f", {result['ratio_summed_wall']}x (summed chunk walls)"
        print(f"new reaches the old {old_steps}-step score {target:.4f}"
              f"{' (recorded)' if a.target is not None else ''} at step {reach}: "
              f"{result['ratio_median_wall']}x faster (steps x median wall/step), "
              f"{result['ratio_median_cpu']}x (CPU){summed}")
    for r in (*rows, result):
        print(json.dumps(r))


if __name__ == "__main__":
    main()
