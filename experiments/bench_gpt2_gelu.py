"""GPT-2 baseline's training step with its GELU as torch's fused kernel (the model's default, "gelu_pytorch_tanh")
against GPT-2's own elementwise spelling of the same formula ("gelu_new"), same weights, same batches, interleaved
in one run, bare loop (forward, backward, clipping, Adam) at batch 256 on CPU; medians over the repeats.

    python -m experiments.bench_gpt2_gelu [--threads 1] [--steps 40] [--repeats 5]

Prints each variant's steps/s, the ratio, the loss difference and the largest relative gradient difference on one
batch, then one JSON object per line: {"bench": "gpt2_gelu", "activation": ..., "steps_per_s": ..., ...}.
"""

from __future__ import annotations

import argparse
import copy
import json
import statistics

import torch
from omegaconf import OmegaConf
from transformers.activations import NewGELUActivation

from aermani import console
from aermani.data.datamodule import FlightDataModule

from .bench_train import compose_train, model_and_optimizer, ready_batches, timed_steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    if min(args.threads, args.steps, args.repeats) < 1 or args.warmup < 0:
        raise SystemExit(f"--threads, --steps and --repeats must be >= 1 and --warmup >= 0, got {args.threads}, "
                         f"{args.steps}, {args.repeats}, {args.warmup}")
    console.setup()
    torch.set_num_threads(args.threads)
    cfg = compose_train("gpt2", [])
    dm = FlightDataModule(OmegaConf.to_container(cfg.data, resolve=True),
                          {"history": int(cfg.window.history), "horizon": int(cfg.window.horizon)})
    dm.setup()
    fused, _ = model_and_optimizer(cfg, dm)
    written_out = copy.deepcopy(fused)
    for block in written_out.transformer.h:
        block.mlp.act = NewGELUActivation()
    models = {"gelu_pytorch_tanh": fused, "gelu_new": written_out}
    batches = ready_batches(dm)

    grads = {}
    for name, m in models.items():
        loss = m.loss(batches[0]["frames"], batches[0]["H"])["loss"]
        params = [p for p in m.parameters() if p.requires_grad]
        grads[name] = (loss.detach(), torch.autograd.grad(loss, params, allow_unused=True))
    (la, ga), (lb, gb) = grads.values()
    rel = max(float((a - b).abs().max() / a.abs().max().clamp_min(1e-30)) for a, b in zip(ga, gb) if a is not None)

    opts = {name: torch.optim.Adam(m.parameters(), lr=3e-4) for name, m in models.items()}
    rates = {name: [] for name in models}
    for _ in range(args.repeats):
        for name, m in models.items():
            wall = timed_steps(m, opts[name], batches, args.steps, args.warmup)[0]
            rates[name].append(args.steps / wall)
    med = {name: statistics.median(v) for name, v in rates.items()}
    print(f"gpt2, batch {dm.batch_size}, {args.threads} thread(s), {args.steps} steps x {args.repeats} repeats")
    for name, r in med.items():
        print(f"  {name:<18} {r:6.1f} steps/s  {r / med['gelu_new']:.2f}x gelu_new")
    print(f"  loss difference {float((la - lb).abs()):.2e}, largest relative gradient difference {rel:.2e}")
    for name, r in med.items():
        print(json.dumps({"bench": "gpt2_gelu", "activation": name, "threads": args.threads,
                          "batch": dm.batch_size, "steps": args.steps, "repeats": args.repeats,
                          "steps_per_s": round(r, 2), "vs_gelu_new": round(r / med["gelu_new"], 3),
                          "loss_diff": float((la - lb).abs()), "max_rel_grad_diff": rel}))


if __name__ == "__main__":
    main()
