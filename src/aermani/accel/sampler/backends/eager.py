"""backend="eager": the lowered core's Python loop, op by op (no build step; the reference for the others)."""

from __future__ import annotations

from aermani.accel.sampler.backends.base import Backend


class EagerBackend(Backend):
    lowerings = ("dense", "taps")

    @classmethod
    def build(cls, core, batch: int, final_step: int, threads: int | None):
        return core
