"""Latency of one control step of the diffusion residual model (the full reverse process) on CPU.

    python -m experiments.bench_inference [--checkpoint <run>/predictor] [--calls 1000] [--threads 2]

Paths: (a) "reference": diffusers scheduler.step in a Python loop calling the denoiser's forward
(encoder/condition once per call); (b) "fast" eager FastDiffusionSampler; (c) its "torchscript",
"compile" and "onnx" (ONNX Runtime, 1 intra-op thread; "onnx2": 2) backends, "native" (the tap lowering as
one C++ loop, accel/sampler/backends/native.py) and "auto" (what the predictor picks by default here); "+taps"
after a backend ("compile+taps") runs the tap lowering (accel/sampler/taps_core.py) instead of the dense one. For
K = 20 DDPM and DDIM with 5 steps, at batch 1 and 10. Also reports the denoiser's FLOPs per call
(torch.utils.flop_counter) and this machine's fp32 matmul rate at the same thread count, so the table says which
fraction of the machine's limit the sampler reaches; --config benchmarks another width, --scheds one schedule only.
Prints a table, then one JSON object per line (--jsonl: also into that file). Weights do not change latency: an
untrained default model is used unless --checkpoint is given.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import torch
from torch.utils.flop_counter import FlopCounterMode

from aermani.accel.sampler.fast import FastDiffusionSampler
from aermani.atomic_files import write_text
from aermani.models.base import WindowSpec, build_model
from aermani.models.diffusion import reference_loop
from aermani.vehicle import arm_vehicle


def latencies(fn, calls: int, warmup: int = 30, pace_hz: float = 0.0) -> tuple[float, float]:
    """p50 and p99 ms of fn(); pace_hz > 0 starts one call per period, as a control loop does (the CPU idles in
    between, so caches and clocks are as cold as they get there), instead of back to back."""
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(calls):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
        if pace_hz > 0:
            time.sleep(max(0.0, 1.0 / pace_hz - (time.perf_counter() - t0)))
    ts.sort()
    return 1e3 * ts[len(ts) // 2], 1e3 * ts[min(len(ts) - 1, int(0.99 * len(ts)))]


def matmul_gflops(n: int = 512, reps: int = 200) -> float:
    a, b = torch.randn(n, n), torch.randn(n, n)
    for _ in range(10):
        a @ b
    t0 = time.perf_counter()
    for _ in range(reps):
        a @ b
    return 2 * n**3 * reps / (time.perf_counter() - t0) / 1e9


def denoiser_flops(model, batch: int) -> int:
    """FLOPs of one reverse process (all steps' denoiser calls + the condition path)."""
    f = torch.randn(batch, model.spec.history + 1, model.spec.frame_dim)
    with FlopCounterMode(display=False) as fc, torch.no_grad():
        cond = model.condition(f)
        x = torch.randn(batch, model.spec.horizon, model.spec.h_dim)
        for t in model.scheduler.timesteps:
            model.denoiser(x, t, cond)
    return int(fc.get_total_flops())


def build(ckpt, **overrides):
    if ckpt:
        from aermani.runtime.artifact import load_artifact

        art = load_artifact(ckpt)
        m = build_model(art.model.name, art.spec, **{**art.model.config, **overrides})
        m.load_state_dict(art.model.state_dict())
        return m.eval()
    return build_model("regime_diffusion", WindowSpec(**arm_vehicle().window_dims()), **overrides).eval()


def two_core_scaling(model, batch: int = 5, rounds: int = 8, seconds: float = 0.5) -> tuple[float, float]:
    """Median ms of one single-threaded native call on `batch` samples alone, and of each of two such calls run at
    once on two threads (how native splits batch 10): what the second core adds on this loop. Alone and together
    alternate for `rounds` rounds, so a change in the shared host's speed hits both."""
    import threading

    from aermani.accel.sampler.backends.native import NativeCore

    cores = [NativeCore(model, batch, threads=1) for _ in range(2)]
    frames = torch.randn(batch, model.spec.history + 1, model.spec.frame_dim)
    noise = torch.randn(cores[0].n_noise, batch, model.spec.horizon, model.spec.h_dim)

    def timed(core, out):
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            t0 = time.perf_counter()
            core(frames, noise)
            out.append(time.perf_counter() - t0)

    alone, both = [], []
    for _ in range(rounds):
        timed(cores[0], alone)
        threads = [threading.Thread(target=timed, args=(c, both)) for c in cores]  # list.append is atomic
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    return 1e3 * sorted(alone)[len(alone) // 2], 1e3 * sorted(both)[len(both) // 2]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--calls", type=int, default=1000)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--backends", default="eager,torchscript,compile,onnx,compile+taps,native",
                    help="comma list; onnx runs with 1 intra-op thread, onnx2 with 2; +taps: the tap lowering")
    ap.add_argument("--ref-calls", type=int, default=300, help="calls for the slow reference path")
    ap.add_argument("--config", default="{}", help='model config overrides as JSON, e.g. \'{"down_dims": [16, 32]}\' '
                    "(architecture changes need no checkpoint: weights do not change latency)")
    ap.add_argument("--scheds", default="ddpm,ddim", help="ddpm (K = 20) and/or ddim (5 steps)")
    ap.add_argument("--pace-hz", type=float, default=0.0,
                    help="start one call per period at this rate (50: the control loop) instead of back to back")
    ap.add_argument("--jsonl", type=Path, help="also write the JSON lines into this file")
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    rate = matmul_gflops()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"threads={torch.get_num_threads()} fp32 512x512 matmul: {rate:.1f} GFLOP/s  load avg(1 min)={load:.2f}"
          + (f"  calls paced at {args.pace_hz:g} Hz" if args.pace_hz > 0 else ""))
    rows = []
    extra = json.loads(args.config)
    if args.checkpoint and extra:
        ap.error("--config changes the architecture: use it without --checkpoint")
    for label, overrides in (("ddpm", {}), ("ddim", dict(inference="ddim", inference_steps=5))):
        if label not in args.scheds.split(","):
            continue
        model = build(args.checkpoint, **extra, **overrides)
        K = len(model.scheduler.timesteps)
        for batch in (1, 10):
            flops = denoiser_flops(model, batch)
            fast = FastDiffusionSampler(model, batch=batch)
            with FlopCounterMode(display=False) as fc:  # the dense-lowered fast path does more, simpler FLOPs
                fast(torch.randn(batch, model.spec.history + 1, model.spec.frame_dim))
            fast_flops = int(fc.get_total_flops())
            frames = torch.randn(batch, model.spec.history + 1, model.spec.frame_dim)
            g = torch.Generator().manual_seed(0)

            def ref(model=model, frames=frames, g=g):
                with torch.inference_mode():
                    return reference_loop(model.denoiser, model.scheduler, model.condition(frames), model.spec, g)

            paths = [("reference", ref, args.ref_calls)]
            for be in args.backends.split(","):
                t0 = time.perf_counter()
                backend, _, lowering = be.partition("+")
                if be.startswith("onnx"):
                    s = FastDiffusionSampler(model, batch=batch, backend="onnx", threads=int(be[4:] or 1))
                else:
                    s = FastDiffusionSampler(model, batch=batch, backend=backend, lowering=lowering or None)
                s(frames, generator=g)  # first call: compiles where the backend does
                setup = time.perf_counter() - t0
                n = s.n_noise
                noise = torch.randn(n, batch, model.spec.horizon, model.spec.h_dim)
                want = fast(frames, noise=noise)
                err = float((s(frames, noise=noise) - want).abs().max())
                # a sanity check against a wrong backend, relative: an untrained model's 20 steps amplify fp32
                # rounding to ~1e-5 of |H| (the tests hold every path to 1e-5 of the reference on trained models)
                if err > 1e-4 * max(1.0, float(want.abs().max())):
                    raise RuntimeError(f"backend {be} disagrees with eager by {err}")
                paths.append((be, (lambda s=s, frames=frames, g=g: s(frames, generator=g)), args.calls, setup))
            for p in paths:
                name, fn, calls = p[:3]
                p50, p99 = latencies(fn, calls, pace_hz=args.pace_hz)
                print(f"  measured {name} {label} B={batch}: p50 {p50:.3f} ms p99 {p99:.3f} ms", flush=True)
                rows.append(dict(path=name, sched=label, K=K, batch=batch, down_dims=list(model.config["down_dims"]),
                                 p50_ms=round(p50, 4), p99_ms=round(p99, 4),
                                 flops=flops, fast_flops=fast_flops, gflops_per_s=round(flops / (p50 * 1e-3) / 1e9, 3),
                                 frac_of_matmul=round(flops / (p50 * 1e-3) / 1e9 / rate, 4),
                                 setup_s=round(p[3], 2) if len(p) > 3 else None))
    ref = {(r["sched"], r["batch"]): r["p50_ms"] for r in rows if r["path"] == "reference"}
    b1 = {(r["sched"], r["path"]): r["p50_ms"] for r in rows if r["batch"] == 1}
    print(f"{'path':12s} {'sched':5s} {'K':>3s} {'B':>3s} {'p50 ms':>8s} {'p99 ms':>8s} {'x ref':>6s} "
          f"{'B10/B1':>6s} {'MFLOP':>7s} {'GFLOP/s':>8s} {'%peak':>6s} {'setup s':>7s}")
    for r in rows:
        speed = ref[(r["sched"], r["batch"])] / r["p50_ms"]
        ratio = r["p50_ms"] / b1[(r["sched"], r["path"])] if r["batch"] == 10 else float("nan")
        print(f"{r['path']:12s} {r['sched']:5s} {r['K']:3d} {r['batch']:3d} {r['p50_ms']:8.3f} {r['p99_ms']:8.3f} "
              f"{speed:6.1f} {ratio:6.2f} {r['flops'] / 1e6:7.2f} {r['gflops_per_s']:8.2f} "
              f"{100 * r['frac_of_matmul']:6.2f} {r['setup_s'] if r['setup_s'] is not None else '':>7}")
    for sched in sorted({r["sched"] for r in rows}):
        fast = [r for r in rows if r["sched"] == sched and r["path"] != "reference"]
        best = {b: min((r for r in fast if r["batch"] == b), key=lambda r: r["p50_ms"]) for b in (1, 10)}
        print(f"best {sched}: B=1 {best[1]['p50_ms']:.3f} ms ({best[1]['path']}), B=10 {best[10]['p50_ms']:.3f} ms "
              f"({best[10]['path']}), B10/B1 {best[10]['p50_ms'] / best[1]['p50_ms']:.2f}")
        # the target as a FLOP rate: batch 10 has 10x the FLOPs of batch 1, so finishing it in 2x batch 1's time
        # takes 5x batch 1's FLOP rate; compared with the 512x512 matmul rate, this machine's practical ceiling
        need = best[10]["flops"] / (2 * best[1]["p50_ms"] * 1e-3) / 1e9
        print(f"  {sched}: batch 10 within 2x the best batch 1 needs {need:.0f} GFLOP/s, {100 * need / rate:.0f}% of "
              f"the matmul rate above (best batch 10 reaches {best[10]['gflops_per_s']:.0f})")
    if "native" in args.backends.split(",") and args.threads >= 2:
        alone, each = two_core_scaling(build(args.checkpoint, **extra))
        print(f"  native, batch 5 on one thread: {alone:.3f} ms alone, {each:.3f} ms each with a second one running "
              f"on the other thread: two cores give {2 * alone / each:.2f}x one core's throughput")
    lines = [json.dumps({**r, "matmul_gflops": round(rate, 2), "threads": args.threads, "load1": round(load, 2),
                         "pace_hz": args.pace_hz}) for r in rows]
    for line in lines:
        print(line)
    if args.jsonl:
        write_text(args.jsonl, "".join(line + "\n" for line in lines))


if __name__ == "__main__":
    main()
