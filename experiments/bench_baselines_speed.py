"""The GP and GPT-2 baselines' hot paths, today's computation against the faster one, interleaved in the same run:

- GPT-2 training step (batch 256, Adam): engine=transformers (GPT2Model.forward) against engine=lean, from the same
  initial weights on the same batches, so the two loss sequences must agree to float32 rounding;
- GP training step (batch 256, Adam): train_path=reference (gpytorch's VariationalELBO) against train_path=diagonal
  (the same ELBO from the predictive variances only), likewise from the same state on the same batches;
- the closed-loop predictor step (OnlinePredictor.estimate, batch 1) of GPT-2 and GP: before, the controller's H_t
  came from predict() (GPT-2: S autoregressive passes through GPT2Model; GP: gpytorch's predictive distribution);
  now from predict_first() (GPT-2: one lean pass over the L+1 frame tokens; GP: a kernel row times a cached vector).

- with --curve STEPS: GPT-2 trained by the Lightning Trainer as train.py does (default sim data, the benchmark's
  searched lr 3e-3) with its settings before the speed work (GPT2_BEFORE: the loss's GELU as torch's kernel, a token
  per frame) against today's defaults plus the --new overrides, each seed old then new: the median CPU time of a
  training step and val/rmse_norm at every --val-every steps, so the speed-up is read at the same loss.

    python -m experiments.bench_baselines_speed [--steps 20] [--calls 500] [--repeats 3] [--threads 1]
- with --new model.config.KEY=VALUE ... and no --curve: only GPT-2's closed-loop step (predict_first, batch 1),
  today's defaults against those model settings.

    python -m experiments.bench_baselines_speed --curve 1500 [--val-every 250] [--seeds 0 1] [--new KEY=VALUE ...]

Untrained default-size models (latency and step time do not depend on the weights). Reports medians over the
repeats of wall and CPU time (the process's; on a shared machine the steadier figure), p50/p99 of the predictor
step, and the ratio old / new per figure; one JSON line per comparison.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import numpy as np
import torch

from aermani.conventions import DATA_SCHEMA
from aermani.data.normalization import Normalizer
from aermani.models.base import WindowSpec, build_model
from aermani.runtime.artifact import Artifact
from aermani.runtime.online import OnlinePredictor
from aermani.vehicle import arm_vehicle

SPEC = WindowSpec(**arm_vehicle().window_dims())


def batches(n: int, size: int = 256) -> list[tuple[torch.Tensor, torch.Tensor]]:
    g = torch.Generator().manual_seed(0)
    return [(torch.randn(size, SPEC.history + 1, SPEC.frame_dim, generator=g),
             torch.randn(size, SPEC.horizon, SPEC.h_dim, generator=g)) for _ in range(n)]


def train_steps(name: str, config: dict, data, state: dict) -> tuple[float, float, list[float]]:
    """(wall, CPU) seconds of len(data) Adam steps of model `name` built with `config` from `state`, and the
    losses."""
    model = build_model(name, SPEC, **config).train()
    model.load_state_dict(state)
    opt = torch.optim.Adam(model.parameters(), lr=3e-4)
    torch.manual_seed(0)  # the GP's q(u) is initialized from the global generator at its first loss
    losses = []
    wall, cpu = time.perf_counter(), time.process_time()
    for frames, H in data:
        opt.zero_grad(set_to_none=True)
        loss = model.loss(frames, H)["loss"]
        loss.backward()
        opt.step()
        losses.append(loss.item())
    return time.perf_counter() - wall, time.process_time() - cpu, losses


def compare_steps(name: str, key: str, old: str, new: str, data, repeats: int) -> dict:
    """The training step of `name` with config key=old against key=new, interleaved repeats, medians."""
    torch.manual_seed(0)
    model = build_model(name, SPEC)
    if name == "gp":
        model.prepare(*data[0], num_train=100 * len(data[0][0]))
    state = model.state_dict()
    for value in (new, old):  # warm-up of both paths' kernels
        train_steps(name, {key: value}, data[:3], state)
    runs: dict[str, list] = {old: [], new: []}
    for _ in range(repeats):
        for value in runs:
            runs[value].append(train_steps(name, {key: value}, data, state))
    med = {v: (statistics.median(r[0] for r in rs) / len(data), statistics.median(r[1] for r in rs) / len(data))
           for v, rs in runs.items()}
    gap = max(abs(x - y) / abs(x) for x, y in zip(runs[old][0][2], runs[new][0][2]))
    row = {"bench": f"{name}_train_step", "old": f"{key}={old}", "new": f"{key}={new}", "batch": len(data[0][0]),
           "steps": len(data), "repeats": repeats, "old_ms_wall": round(med[old][0] * 1e3, 1),
           "new_ms_wall": round(med[new][0] * 1e3, 1), "old_ms_cpu": round(med[old][1] * 1e3, 1),
           "new_ms_cpu": round(med[new][1] * 1e3, 1), "ratio_wall": round(med[old][0] / med[new][0], 2),
           "ratio_cpu": round(med[old][1] / med[new][1], 2), "max_rel_loss_gap": gap}
    print(f"{name} training step: {key}={old} {row['old_ms_wall']} ms wall / {row['old_ms_cpu']} ms CPU, {new} "
          f"{row['new_ms_wall']} / {row['new_ms_cpu']} ms: {row['ratio_wall']}x wall, {row['ratio_cpu']}x CPU; "
          f"losses over {len(data)} steps agree to {gap:.1e} (relative)", flush=True)
    return row


def predictor(name: str, old: bool, config: dict | None = None) -> OnlinePredictor:
    """The online predictor of an untrained `name`; old: predict()'s first step (before predict_first existed);
    config: model settings over the defaults (else GPT-2's old one runs the transformers engine)."""
    torch.manual_seed(0)
    if config is None:
        config = {"engine": "transformers"} if name == "gpt2" and old else {}
    model = build_model(name, SPEC, **config)
    frames, H = batches(1)[0]
    model.prepare(frames, H, num_train=len(frames))
    if name == "gp":
        model.loss(frames, H)  # initializes q(u), as training does
    norm = Normalizer(np.zeros(SPEC.frame_dim), np.ones(SPEC.frame_dim), np.zeros(SPEC.h_dim), np.ones(SPEC.h_dim))
    pred = OnlinePredictor(Artifact(model.eval(), norm.eval(), SPEC, {"schema": DATA_SCHEMA}))
    if old:  # today's call: the whole horizon from predict(); the GP's mean from gpytorch's predictive
        m = pred.model
        full = (lambda f, g=None: m._predictive(f)[0]) if name == "gp" else (lambda f, g=None: m.predict(f, g)[:, 0])
        m.predict_first = full
    rng = np.random.default_rng(0)
    for _ in range(SPEC.history + 1):
        pred.push(*(rng.normal(size=SPEC.chi_dim) for _ in range(3)))
    return pred


def step_times(pred: OnlinePredictor, calls: int) -> tuple[list[float], list[float]]:
    walls, cpus = [], []
    for _ in range(calls):
        w, c = time.perf_counter(), time.thread_time()
        pred.estimate()
        walls.append(time.perf_counter() - w)
        cpus.append(time.thread_time() - c)
    return walls, cpus


def pct(x: list[float], q: float) -> float:
    return float(np.percentile(x, q)) * 1e3


# GPT-2's settings before the speed work, as Hydra overrides of today's defaults
GPT2_BEFORE = ("model.config.train_path=reference", "model.config.frames_per_token=1")
GPT2_LR = 3e-3  # the benchmark's searched rate (experiments/results/lr_search.md)


class _Curve:
    """A Lightning callback (built lazily: lightning is imported only for --curve) recording each training step's
    CPU time (this process's, between batch start and end) and val/rmse_norm at every validation."""

    @staticmethod
    def make():
        import lightning as L

        class Curve(L.Callback):
            def __init__(self):
                self.step_cpu, self.val, self._start = [], {}, 0.0

            def on_train_batch_start(self, trainer, *args):
                self._start = time.process_time()

            def on_train_batch_end(self, trainer, *args):
                self.step_cpu.append(time.process_time() - self._start)

            def on_validation_end(self, trainer, *args):
                self.val[trainer.global_step] = float(trainer.callback_metrics["val/rmse_norm"])

        return Curve()


def gpt2_run(overrides: list[str], seed: int, steps: int, val_every: int):
    """One GPT-2 training of `steps` steps as train.py runs it (its seed, data module, Trainer node), no logger or
    checkpoints: the Curve callback after it."""
    import hydra
    from omegaconf import OmegaConf

    from aermani.data.datamodule import FlightDataModule
    from aermani.training.run import build_module
    from experiments.bench_train import compose_train
    import lightning as L

    cfg = compose_train("gpt2", [f"seed={seed}", f"model.optimizer.lr={GPT2_LR}", *overrides])
    L.seed_everything(seed, workers=True)
    dm = FlightDataModule(OmegaConf.to_container(cfg.data, resolve=True),
                          {"history": int(cfg.window.history), "horizon": int(cfg.window.horizon)}, shuffle_seed=seed)
    module = build_module(cfg, dm.spec)
    curve = _Curve.make()
    trainer = hydra.utils.instantiate(cfg.trainer, logger=False, callbacks=[curve], enable_checkpointing=False,
                                      enable_progress_bar=False, max_steps=steps, val_check_interval=val_every)
    trainer.fit(module, datamodule=dm)
    return curve


def gpt2_curve(steps: int, val_every: int, seeds: list[int], new: list[str], warmup: int = 20) -> list[dict]:
    """GPT2_BEFORE against today's defaults with the overrides `new`: per seed, the median training-step CPU time
    and the val/rmse_norm curve of each; printed as a table, returned as rows."""
    from aermani import console

    console.setup()
    rows = []
    for seed in seeds:
        for label, overrides in (("old", list(GPT2_BEFORE)), ("new", list(new))):
            wall = time.perf_counter()
            c = gpt2_run(overrides, seed, steps, val_every)
            rows.append({"bench": "gpt2_curve", "variant": label, "seed": seed, "steps": steps,
                         "step_ms_cpu": round(statistics.median(c.step_cpu[warmup:]) * 1e3, 2),
                         "run_wall_s": round(time.perf_counter() - wall, 1), "val_rmse_norm": c.val})
            print(f"seed {seed} {label}: {rows[-1]['step_ms_cpu']} ms CPU a step (median after {warmup}), "
                  f"val/rmse_norm " + " ".join(f"{k}:{v:.4f}" for k, v in c.val.items()), flush=True)
    olds = [r for r in rows if r["variant"] == "old"]
    news = [r for r in rows if r["variant"] == "new"]
    t_old = statistics.median(r["step_ms_cpu"] for r in olds)
    t_new = statistics.median(r["step_ms_cpu"] for r in news)
    print(f"gpt2 training step (Lightning, batch 256, 1 thread): old {t_old:.1f} ms CPU, new {t_new:.1f} ms: "
          f"{t_old / t_new:.2f}x (medians over seeds {' '.join(map(str, seeds))})")
    print(f"{'step':>6} " + " ".join(f"{'old s' + str(s):>9} {'new s' + str(s):>9}" for s in seeds)
          + f" {'old mean':>9} {'new mean':>9} {'new-old':>8} {'old seed sd':>11}")
    for step in olds[0]["val_rmse_norm"]:
        o = [r["val_rmse_norm"][step] for r in olds]
        n = [r["val_rmse_norm"][step] for r in news]
        sd = statistics.stdev(o) if len(o) > 1 else float("nan")
        print(f"{step:>6} " + " ".join(f"{a:>9.4f} {b:>9.4f}" for a, b in zip(o, n))
              + f" {statistics.mean(o):>9.4f} {statistics.mean(n):>9.4f}"
              f" {statistics.mean(n) - statistics.mean(o):>+8.4f} {sd:>11.4f}")
    rows.append({"bench": "gpt2_curve_summary", "old": " ".join(GPT2_BEFORE), "new": " ".join(new) or "defaults",
                 "old_step_ms_cpu": t_old, "new_step_ms_cpu": t_new, "ratio_cpu": round(t_old / t_new, 2)})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--calls", type=int, default=500)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--curve", type=int, default=0, metavar="STEPS",
                    help="instead: GPT-2's training curve before the speed work against today's, STEPS steps")
    ap.add_argument("--val-every", type=int, default=250, help="--curve: steps between validations")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="--curve: training seeds")
    ap.add_argument("--new", nargs="*", default=[], metavar="KEY=VALUE",
                    help="--curve: Hydra overrides of the new side (default: today's defaults as they are)")
    a = ap.parse_args()
    if min(a.steps, a.calls, a.repeats, a.threads, a.val_every) < 1 or a.curve < 0:
        raise SystemExit("--steps, --calls, --repeats, --threads and --val-every must be >= 1, --curve >= 0")
    if any("=" not in o for o in a.new):
        raise SystemExit(f"--new takes Hydra overrides KEY=VALUE, got {a.new}")
    torch.set_num_threads(a.threads)
    load0 = os.getloadavg()[0]
    print(f"{a.threads} thread(s), {os.cpu_count()} CPUs, load average {load0:.1f} at start")
    if a.curve:
        for r in gpt2_curve(a.curve, a.val_every, a.seeds, a.new):
            print(json.dumps(r))
        print(f"load average {os.getloadavg()[0]:.1f} at end")
        return
    rows = []
    if a.new:  # GPT-2's closed-loop step (predict_first), today's defaults against the --new model settings
        config = {}
        for o in a.new:
            key, _, value = o.partition("=")
            if not key.startswith("model.config."):
                raise SystemExit(f"--new without --curve takes model.config.KEY=VALUE overrides, got {o!r}")
            config[key.removeprefix("model.config.")] = int(value) if value.lstrip("-").isdigit() else value
        rows.append(compare_predictors("gpt2", {"old": predictor("gpt2", False), "new": predictor("gpt2", False,
                                                                                                   config)}, a))
        print(f"load average {os.getloadavg()[0]:.1f} at end")
        for r in rows:
            print(json.dumps(r))
        return

    data = batches(a.steps)
    rows.append(compare_steps("gpt2", "engine", "transformers", "lean", data, a.repeats))
    rows.append(compare_steps("gp", "train_path", "reference", "diagonal", data, a.repeats))

    for name in ("gpt2", "gp"):
        rows.append(compare_predictors(name, {"old": predictor(name, True), "new": predictor(name, False)}, a))
    print(f"load average {os.getloadavg()[0]:.1f} at end")
    for r in rows:
        print(json.dumps(r))


def compare_predictors(name: str, preds: dict, a) -> dict:
    """p50 / p99 (wall and thread CPU) of the closed-loop step of the predictors preds["old"] and preds["new"],
    interleaved repeats of a.calls calls; printed, returned as a row."""
    ref = preds["old"].estimate()
    diff = float(np.max(np.abs(preds["new"].estimate() - ref)))
    samples = {k: ([], []) for k in preds}
    for _ in range(a.repeats):
        for k, p in preds.items():
            w, c = step_times(p, a.calls)
            samples[k][0].extend(w)
            samples[k][1].extend(c)
    fig = {k: {"p50": pct(w, 50), "p99": pct(w, 99), "cpu_p50": pct(c, 50), "cpu_p99": pct(c, 99)}
           for k, (w, c) in samples.items()}
    row = {"bench": "predictor_step", "model": name, "calls": a.calls * a.repeats,
           **{f"{k}_{f}_ms": round(v, 3) for k, d in fig.items() for f, v in d.items()},
           "ratio_p50": round(fig["old"]["p50"] / fig["new"]["p50"], 1),
           "ratio_p99": round(fig["old"]["p99"] / fig["new"]["p99"], 1), "max_abs_diff_H": diff}
    print(f"{name} predictor step: before p50 {fig['old']['p50']:.3f} / p99 {fig['old']['p99']:.3f} ms "
          f"(CPU {fig['old']['cpu_p50']:.3f} / {fig['old']['cpu_p99']:.3f}), now p50 {fig['new']['p50']:.3f} / "
          f"p99 {fig['new']['p99']:.3f} ms (CPU {fig['new']['cpu_p50']:.3f} / {fig['new']['cpu_p99']:.3f}): "
          f"{row['ratio_p50']}x p50, {row['ratio_p99']}x p99; H_t differs by {diff:.1e}")
    return row


if __name__ == "__main__":
    main()
