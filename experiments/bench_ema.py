"""The training module's EMA update (aermani.training.ema: one multi-tensor lerp into an eval copy of the model)
against diffusers' `EMAModel` with the same decay rule (foreach on and off, plus the `copy_to` into a model that
it needs before each validation, as it keeps shadow tensors of its own), on the proposed model's parameters at the
default config, CPU.

    python -m experiments.bench_ema [--threads 1] [--steps 200] [--repeats 7] [--model regime_diffusion]

Prints each variant's microseconds per update (median over the interleaved repeats), its ratio to the module's
update, and the largest difference from the module's average after as many updates of moving weights; then one
JSON object per line.
"""

from __future__ import annotations

import argparse
import copy
import json
import statistics
import time

import torch
from diffusers.training_utils import EMAModel

from aermani.models.base import WindowSpec, build_model
from aermani.training.ema import WeightAverage
from aermani.vehicle import load_vehicle

DECAY = 0.999


class ModuleEMA:
    """The training module's average (aermani.training.ema)."""

    def __init__(self, model):
        self.average, self.step_count = WeightAverage(model, DECAY), 0

    def step(self) -> None:
        self.average.update(self.step_count)
        self.step_count += 1

    def averaged(self) -> torch.nn.Module:
        return self.average.model


class DiffusersEMA:
    """diffusers' EMAModel; its shadow tensors are copied into an eval model before each use."""

    def __init__(self, model, foreach: bool):
        self.model, self.target = model, copy.deepcopy(model).requires_grad_(False)
        # Update k (from 0) decays by (1 + k) / (10 + k) in both, except the first: EMAModel copies the weights
        # outright there (decay 0), the module keeps 0.1 of the initial weights.
        self.ema = EMAModel(model.parameters(), decay=DECAY, foreach=foreach)

    def step(self) -> None:
        self.ema.step(self.model.parameters())

    def averaged(self) -> torch.nn.Module:
        self.ema.copy_to(self.target.parameters())
        return self.target


def timed(make, steps: int) -> float:
    ema = make()
    start = time.perf_counter()
    for _ in range(steps):
        ema.step()
    ema.averaged()
    return (time.perf_counter() - start) / steps


def averaged_after_moves(make, model, steps: int) -> torch.nn.Module:
    """The average after `steps` updates while the weights move as an optimizer would move them (same moves for
    every variant)."""
    start = copy.deepcopy(model.state_dict())
    ema, gen = make(), torch.Generator().manual_seed(1)
    for _ in range(steps):
        with torch.no_grad():
            for p in model.parameters():
                p.add_(torch.randn(p.shape, generator=gen) * 1e-3)
        ema.step()
    out = copy.deepcopy(ema.averaged())
    model.load_state_dict(start)
    return out


def max_diff(a: torch.nn.Module, b: torch.nn.Module) -> float:
    return max((x - y).abs().max().item() for x, y in zip(a.parameters(), b.parameters()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--model", default="regime_diffusion")
    args = ap.parse_args()
    if min(args.threads, args.steps, args.repeats) < 1:
        raise SystemExit(f"--threads, --steps and --repeats must be >= 1, got {args.threads}, {args.steps}, "
                         f"{args.repeats}")
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    model = build_model(args.model, WindowSpec(**load_vehicle("arm").window_dims()))
    n_params = sum(p.numel() for p in model.parameters())
    variants = {"module": lambda: ModuleEMA(model),
                "diffusers_foreach": lambda: DiffusersEMA(model, True),
                "diffusers_loop": lambda: DiffusersEMA(model, False)}
    times = {name: [] for name in variants}
    for _ in range(args.repeats):  # interleaved, so load drifts hit every variant alike
        for name, make in variants.items():
            times[name].append(timed(make, args.steps))
    results = {name: averaged_after_moves(make, model, args.steps) for name, make in variants.items()}
    base = statistics.median(times["module"])
    print(f"{args.model}: {n_params} parameters in {len(list(model.parameters()))} tensors, {args.threads} thread(s), "
          f"{args.steps} updates x {args.repeats} repeats")
    rows = []
    for name in variants:
        med = statistics.median(times[name])
        diff = max_diff(results[name], results["module"])
        print(f"  {name:18s} {med * 1e6:8.1f} us/update  x{med / base:5.2f} of module  max |diff| {diff:.2e}")
        rows.append({"bench": "ema", "variant": name, "model": args.model, "us_per_update": med * 1e6,
                     "ratio_to_module": med / base, "max_abs_diff": diff, "threads": args.threads})
    for row in rows:
        print(json.dumps(row))


if __name__ == "__main__":
    main()
