"""backend="compile": torch.compile (inductor) of either lowering; the first call compiles (minutes for taps)."""

from __future__ import annotations

import torch

from aermani.accel.sampler.backends.base import Backend


class CompileBackend(Backend):
    lowerings = ("dense", "taps")

    @classmethod
    def build(cls, core, batch: int, final_step: int, threads: int | None):
        return torch.compile(core, dynamic=False, fullgraph=True)
