"""Training throughput of a residual model at batch 256 on CPU, and the cost of the data pipeline plus
Lightning over the bare forward/backward/step of the same model, measured in the same run.

    python experiments/bench_train.py [--model regime_diffusion] [--steps 60] [--repeats 3]

Prints a readable table and one JSON object per line, e.g.
{"bench": "train_throughput", "model": ..., "path": "lightning", "samples_per_s": ..., "overhead": ...}
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import lightning as L
import torch
from omegaconf import OmegaConf

from aermani.data.datamodule import FlightDataModule
from aermani.models.base import WindowSpec
from aermani.training.run import build_module

ROOT_CONF = "conf"


class _StepTimer(L.Callback):
    """Wall time of the training steps after a warm-up, as Lightning runs them (data loading included)."""

    def __init__(self, warmup: int):
        self.warmup, self.start, self.end = warmup, None, None

    def on_train_batch_start(self, trainer, *args):
        if trainer.global_step == self.warmup:
            self.start = time.perf_counter()

    def on_train_batch_end(self, trainer, *args):
        self.end = time.perf_counter()


def _compose(model: str, overrides: list[str]):
    from hydra import compose, initialize_config_dir
    from pathlib import Path

    with initialize_config_dir(str(Path(ROOT_CONF).resolve()), version_base="1.3"):
        cfg = compose("train", overrides=[f"model={model}", "paths.output_dir=/tmp/aermani_bench", *overrides])
    return cfg


def bare(cfg, dm, steps: int, warmup: int) -> float:
    module = build_module(cfg, dm.spec)
    model = module.model.train()
    opt = module.optimizer_factory(params=model.parameters())
    loader = iter(dm.train_dataloader())
    batches = [next(loader) for _ in range(8)]  # pre-assembled: no data pipeline in this loop
    for i in range(warmup + steps):
        if i == warmup:
            start = time.perf_counter()
        b = batches[i % len(batches)]
        opt.zero_grad(set_to_none=True)
        loss = model.loss(b["frames"], b["H"])["loss"]
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)  # as the Trainer does (gradient_clip_val)
        opt.step()
    return time.perf_counter() - start


def lightning(cfg, dm, steps: int, warmup: int) -> float:
    module = build_module(cfg, dm.spec)
    timer = _StepTimer(warmup)
    trainer = L.Trainer(accelerator="cpu", devices=1, max_steps=warmup + steps, logger=False,
                        enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False,
                        limit_val_batches=0, gradient_clip_val=1.0, callbacks=[timer])
    trainer.fit(module, datamodule=dm)
    return timer.end - timer.start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="regime_diffusion")
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("overrides", nargs="*", help="Hydra overrides, e.g. data.flight_s=60")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    cfg = _compose(args.model, args.overrides)
    spec = WindowSpec(history=cfg.window.history, horizon=cfg.window.horizon)
    dm = FlightDataModule(OmegaConf.to_container(cfg.data, resolve=True), spec)
    dm.setup()
    batch = dm.batch_size
    times = {"bare": [], "lightning": []}
    for _ in range(args.repeats):  # interleaved so machine noise hits both paths alike
        times["bare"].append(bare(cfg, dm, args.steps, args.warmup))
        times["lightning"].append(lightning(cfg, dm, args.steps, args.warmup))
    med = {k: statistics.median(v) for k, v in times.items()}
    overhead = med["lightning"] / med["bare"] - 1.0
    print(f"\n{args.model}: batch {batch}, {args.steps} steps x {args.repeats} repeats, {args.threads} threads")
    print(f"{'path':<12}{'median s':>10}{'samples/s':>12}{'steps/s':>10}")
    for k, v in med.items():
        print(f"{k:<12}{v:>10.3f}{batch * args.steps / v:>12.0f}{args.steps / v:>10.1f}")
    print(f"data pipeline + Lightning overhead over bare: {100 * overhead:+.1f}% (target <= +15%)")
    for k, v in med.items():
        print(json.dumps({"bench": "train_throughput", "model": args.model, "path": k, "batch": batch,
                          "steps": args.steps, "median_s": round(v, 4),
                          "samples_per_s": round(batch * args.steps / v, 1),
                          "overhead": round(overhead, 4) if k == "lightning" else 0.0}))


if __name__ == "__main__":
    main()
