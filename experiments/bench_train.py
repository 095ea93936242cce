"""Training throughput of a residual model at batch 256 on CPU: the diffusion models' train paths side by side
(reference: plain torch layers, fast: accel/layers/fast, fused: accel/layers/fused with its C++ kernels), each as the
bare forward/backward/step loop and under the Lightning Trainer with the data pipeline, at each thread count asked for,
interleaved in the same run (every repeat runs every path once), medians over the repeats.

    python -m experiments.bench_train [--model regime_diffusion] [--steps 60] [--repeats 3] [--threads 1 2]
        [--paths reference fast fused] [--loops bare lightning]

Per (threads, train path, loop): samples/s, steps/s, the projected wall of 50k steps (no validation), the
Lightning loop's overhead over the bare loop (of the medians, and as the median of each repeat's own ratio), and the
FLOP rate reached against a 2048x192x64 float32 matmul timed in the same run (the GEMM shape of the model's
convolutions). FLOPs per step are counted once by torch.utils.flop_counter on the reference step.
Also the process's CPU time per step ("cpu ms"; under load from other jobs the steadier figure, since wall time
counts the waits for a core; data-loader workers are not counted). Prints a readable table ("vs ref": samples/s
over the first path's, same threads and loop; "cpu vs ref": the first path's CPU time over this one's) and one
JSON object per line, e.g. {"bench": "train_throughput", "model": ..., "threads": 2, "train_path": "fused",
"loop": "bare", ..., "vs_first_path": 1.5, "cpu_vs_first_path": 1.6}
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import lightning as L
import torch
from omegaconf import OmegaConf
from torch.utils.flop_counter import FlopCounterMode

from aermani import console
from aermani.data.datamodule import FlightDataModule
from aermani.accel.layers import TRAIN_PATHS
from aermani.training.run import build_module

ROOT_CONF = "conf"


class _StepTimer(L.Callback):
    """Wall time of the training steps after a warm-up, as Lightning runs them (data loading included)."""

    def __init__(self, warmup: int):
        self.warmup, self.start, self.end = warmup, None, None

    def on_train_batch_start(self, trainer, *args):
        if trainer.global_step == self.warmup:
            self.start = _clocks()

    def on_train_batch_end(self, trainer, *args):
        self.end = _clocks()


def _clocks() -> tuple[float, float, float]:
    """(wall, this process's CPU time, the main thread's CPU time): on a loaded machine the CPU times are the
    steadier measures of the work. The main thread's excludes the OpenMP workers (their spinning too) and the
    time the VM's vCPU was taken away, so Lightning's extra work, all on the main thread, shows in it."""
    return time.perf_counter(), time.process_time(), time.thread_time()


def _since(start: tuple[float, float, float]) -> tuple[float, float, float]:
    return tuple(b - a for a, b in zip(start, _clocks()))


def compose_train(model: str, overrides: list[str]):
    from hydra import compose, initialize_config_dir
    from pathlib import Path

    with initialize_config_dir(str(Path(ROOT_CONF).resolve()), version_base="1.3"):
        cfg = compose("train", overrides=[f"model={model}", "paths.output_dir=/tmp/aermani_bench", *overrides])
    return cfg


def _step(model, opt, b) -> None:
    opt.zero_grad(set_to_none=True)
    loss = model.loss(b["frames"], b["H"])["loss"]
    loss.backward()
    torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)  # as the Trainer does (gradient_clip_val)
    opt.step()


def model_and_optimizer(cfg, dm):
    module = build_module(cfg, dm.spec)
    model = module.model.train()
    return model, module.optimizer_factory(params=model.parameters())


def bare(cfg, dm, steps: int, warmup: int) -> tuple[float, float, float]:
    model, opt = model_and_optimizer(cfg, dm)
    return timed_steps(model, opt, ready_batches(dm), steps, warmup)


def ready_batches(dm, n: int = 8) -> list[dict]:
    """n training batches assembled beforehand: the bare loop runs no data pipeline."""
    loader = iter(dm.train_dataloader())
    return [next(loader) for _ in range(n)]


def timed_steps(model, opt, batches, steps: int, warmup: int) -> tuple[float, float, float]:
    """_clocks() over `steps` bare training steps after `warmup` untimed ones, cycling through `batches`."""
    for i in range(warmup + steps):
        if i == warmup:
            start = _clocks()
        _step(model, opt, batches[i % len(batches)])
    return _since(start)


def step_flops(cfg, dm) -> int:
    """FLOPs of one training step (forward + backward) as torch's flop counter sees it (matmuls, convolutions)."""
    model, opt = model_and_optimizer(cfg, dm)
    b = next(iter(dm.train_dataloader()))
    with FlopCounterMode(display=False) as counter:
        _step(model, opt, b)
    return counter.get_total_flops()


def profile(cfg, dm, steps: int, rows: int) -> str:
    """torch.profiler table (self CPU time) of `steps` bare training steps after a warm-up."""
    from torch.profiler import ProfilerActivity
    from torch.profiler import profile as torch_profile

    model, opt = model_and_optimizer(cfg, dm)
    b = next(iter(dm.train_dataloader()))
    for _ in range(5):
        _step(model, opt, b)
    with torch_profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(steps):
            _step(model, opt, b)
    return prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=rows)


def matmul_rate(repeats: int = 200) -> float:
    """FLOP/s of a float32 (2048 x 192) @ (192 x 64) product at the current thread count."""
    a, b = torch.randn(2048, 192), torch.randn(192, 64)
    for _ in range(10):
        a @ b
    start = time.perf_counter()
    for _ in range(repeats):
        a @ b
    return 2 * 2048 * 192 * 64 * repeats / (time.perf_counter() - start)


def lightning(cfg, dm, steps: int, warmup: int) -> tuple[float, float, float]:
    module = build_module(cfg, dm.spec)
    timer = _StepTimer(warmup)
    trainer = L.Trainer(accelerator="cpu", devices=1, max_steps=warmup + steps, logger=False,
                        enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False,
                        limit_val_batches=0, gradient_clip_val=1.0, callbacks=[timer])
    trainer.fit(module, datamodule=dm)
    return tuple(b - a for a, b in zip(timer.start, timer.end))


LOOPS = {"bare": bare, "lightning": lightning}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="regime_diffusion")
    ap.add_argument("--steps", type=int, default=60)
    # 40: steady state, as a 50k-step run sees it. The first steps run slower (allocator and OpenMP pool warming,
    # and after Lightning's start-up the dataset just loaded again), which a short warm-up counts as the path's
    # speed and as Lightning's overhead (docs/decisions.md, "bench_train.py times steady state")
    ap.add_argument("--warmup", type=int, default=40)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--paths", nargs="+", default=list(TRAIN_PATHS), choices=TRAIN_PATHS,
                    help="train paths to compare; ratios are against the first")
    ap.add_argument("--loops", nargs="+", default=list(LOOPS), choices=LOOPS)
    ap.add_argument("--profile", type=int, default=0, metavar="ROWS",
                    help="print a torch.profiler table of this many ops per (threads, path) instead of timing")
    ap.add_argument("overrides", nargs="*", help="Hydra overrides, e.g. data.flight_s=60")
    args = ap.parse_args()
    if any(t < 1 for t in args.threads) or args.steps < 1 or args.repeats < 1:
        raise SystemExit(f"--threads, --steps and --repeats must be >= 1, got {args.threads}, {args.steps}, "
                         f"{args.repeats}")
    console.setup()  # Lightning's tips and known-harmless warnings stay out of the figures
    cfgs = {p: compose_train(args.model, [*args.overrides, f"model.config.train_path={p}"]) for p in args.paths}
    cfg0 = cfgs[args.paths[0]]
    dm = FlightDataModule(OmegaConf.to_container(cfg0.data, resolve=True),  # widths: the data's vehicle
                          {"history": int(cfg0.window.history), "horizon": int(cfg0.window.horizon)})
    dm.setup()
    batch = dm.batch_size
    if args.profile:
        for threads in args.threads:
            torch.set_num_threads(threads)
            for p in args.paths:
                print(f"\n== {args.model} train_path={p}, batch {batch}, {threads} threads, {args.steps} steps")
                print(profile(cfgs[p], dm, args.steps, args.profile))
        return
    flops = step_flops(cfgs[args.paths[0]], dm)
    rows = []
    for threads in args.threads:
        torch.set_num_threads(threads)
        times = {(p, loop): [] for p in args.paths for loop in args.loops}
        rates = []
        for _ in range(args.repeats):  # interleaved so machine noise hits every path alike
            rates.append(matmul_rate())
            for p in args.paths:
                for loop in args.loops:
                    times[(p, loop)].append(LOOPS[loop](cfgs[p], dm, args.steps, args.warmup))
        mm = statistics.median(rates)
        for (p, loop), v in times.items():
            med, cpu, main = (statistics.median(x) for x in zip(*v))
            rows.append({"bench": "train_throughput", "model": args.model, "threads": threads, "train_path": p,
                         "loop": loop, "batch": batch, "steps": args.steps, "median_s": round(med, 4),
                         "cpu_ms_per_step": round(1e3 * cpu / args.steps, 2),
                         "main_thread_cpu_ms_per_step": round(1e3 * main / args.steps, 2),
                         "samples_per_s": round(batch * args.steps / med, 1),
                         "steps_per_s": round(args.steps / med, 2),
                         "projected_50k_steps_min": round(50000 * med / args.steps / 60, 1),
                         "gflop_per_step": round(flops / 1e9, 3),
                         "gflop_per_s": round(flops * args.steps / med / 1e9, 1),
                         "matmul_gflop_per_s": round(mm / 1e9, 1),
                         "share_of_matmul_rate": round(flops * args.steps / med / mm, 3)})
            bare_v = times.get((p, "bare"))
            if bare_v is not None:  # the loop over the bare loop, of the medians and as the median of each
                # repeat's own ratio (the VM's drift between repeats cancels)
                walls, bare_walls = ([w for w, *_ in x] for x in (v, bare_v))
                rows[-1]["lightning_overhead"] = round(med / statistics.median(bare_walls) - 1.0, 4)
                rows[-1]["lightning_overhead_paired"] = round(statistics.median(
                    a / b - 1.0 for a, b in zip(walls, bare_walls)), 4)
    print(f"\n{args.model}: batch {batch}, {args.steps} steps x {args.repeats} repeats, "
          f"{flops / 1e9:.3f} GFLOP per step")
    print(f"{'threads':<8}{'path':<11}{'loop':<11}{'samples/s':>10}{'steps/s':>9}{'50k min':>9}{'GFLOP/s':>9}"
          f"{'of mm':>7}{'vs ref':>8}{'cpu ms':>8}{'cpu vs ref':>11}")
    base = {(r["threads"], r["loop"]): r for r in rows if r["train_path"] == args.paths[0]}
    for r in rows:
        b = base[(r["threads"], r["loop"])]
        ratio = r["vs_first_path"] = round(r["samples_per_s"] / b["samples_per_s"], 3)
        cpu_ratio = r["cpu_vs_first_path"] = round(b["cpu_ms_per_step"] / r["cpu_ms_per_step"], 3)
        print(f"{r['threads']:<8}{r['train_path']:<11}{r['loop']:<11}{r['samples_per_s']:>10.0f}"
              f"{r['steps_per_s']:>9.1f}{r['projected_50k_steps_min']:>9.1f}{r['gflop_per_s']:>9.1f}"
              f"{r['share_of_matmul_rate']:>7.1%}{ratio:>7.2f}x{r['cpu_ms_per_step']:>8.1f}{cpu_ratio:>10.2f}x")
    for r in rows:
        print(json.dumps(r))
    bare_of = {(r["threads"], r["train_path"]): r for r in rows if r["loop"] == "bare"}
    overheads = [f"{r['threads']} threads {r['train_path']}: {r['lightning_overhead']:+.1%} of medians, "
                 f"{r['lightning_overhead_paired']:+.1%} paired, main-thread CPU "
                 f"{r['main_thread_cpu_ms_per_step'] - b['main_thread_cpu_ms_per_step']:+.2f} ms a step"
                 for r in rows if r["loop"] == "lightning" and (b := bare_of.get((r["threads"], r["train_path"])))]
    if overheads:
        print("Lightning + data over the bare loop: " + "; ".join(overheads))


if __name__ == "__main__":
    main()
