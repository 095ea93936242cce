"""backend="torchscript": the dense core scripted, frozen and optimized for inference (built in ~0.1 s)."""

from __future__ import annotations

import torch

from aermani.accel.sampler.backends.base import Backend


class TorchScriptBackend(Backend):
    lowerings = ("dense",)

    @classmethod
    def build(cls, core, batch: int, final_step: int, threads: int | None):
        return torch.jit.optimize_for_inference(torch.jit.freeze(torch.jit.script(core)))
