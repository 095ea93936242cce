"""The exponential moving average of a model's weights that validation scores and the artifact deploys.

The average is kept in an eval copy of the model, updated in place by one multi-tensor lerp per step. It is the
average diffusers' `EMAModel` computes with `use_ema_warmup=False` (the same decay (1 + k) / (10 + k), capped), but
that class allocates a difference per tensor each update and keeps shadow tensors that must be copied into a model
before every validation, which made its update several times slower here (docs/decisions.md, "EMA").
"""

from __future__ import annotations

import copy

import torch


def warmup_decay(step: int, decay: float) -> float:
    """The decay of update `step` (from 0): small at first so the average follows the early weights fast."""
    return min(decay, (1 + step) / (10 + step))


class WeightAverage:
    """An averaged copy of `model` (parameters averaged, buffers copied), updated by `update(step)`; decay in [0, 1)."""

    def __init__(self, model: torch.nn.Module, decay: float):
        self.decay = decay
        self.model = copy.deepcopy(model).requires_grad_(False).eval()
        self.bind(model)

    def bind(self, model: torch.nn.Module) -> None:
        """List the tensors the update walks (again after the weights move to a device: listing them every step
        costs a noticeable share of a small model's step)."""
        self._pairs = (list(self.model.parameters()), list(model.parameters()),
                       list(zip(self.model.buffers(), model.buffers())))

    @torch.no_grad()
    def update(self, step: int) -> None:
        averaged, live, buffers = self._pairs
        torch._foreach_lerp_(averaged, live, 1.0 - warmup_decay(step, self.decay))
        for b_avg, b in buffers:
            b_avg.copy_(b)
