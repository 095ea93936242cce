"""The Sampler, accel's seam for inference: how the runtime runs a diffusion model's reverse process.

    Sampler(model, backend)(frames, n, generator, steps)      n draws per window, for scoring (open loop, validation)
    FastDiffusionSampler(model, batch, backend, final_step)   a fixed batch of chains per call (the online predictor)

Backend "eager" of the Sampler is the model's own reverse process (models.diffusion.reference_draws); any other
(backends.BACKENDS, "auto" the fastest here) runs a lowering of the model (lowering.py, dense_core.py, taps_core.py)
through that backend (backends/): draws.py for the Sampler, fast.py for the fixed batch, whose "eager" runs the
lowering op by op. All draw the same noise in the same order and give the same numbers to float32 rounding (tests).
Export writes the dense lowering (DenseCore) to TorchScript or, traced by to_onnx_bytes, to ONNX. Code outside accel
imports these names from here only (tests/test_imports.py).
"""

from __future__ import annotations

import logging

from aermani.accel.sampler.backends import check_name
from aermani.accel.sampler.backends.onnx_rt import FixedStep, to_onnx_bytes
from aermani.accel.sampler.dense_core import DenseCore
from aermani.accel.sampler.draws import FastDraws
from aermani.accel.sampler.fast import FastDiffusionSampler
from aermani.models.diffusion import reference_draws

__all__ = ["DenseCore", "FastDiffusionSampler", "FixedStep", "Sampler", "check_name", "to_onnx_bytes"]
log = logging.getLogger(__name__)
_STATED: set[str] = set()  # {"eager"} once its log line is out


class Sampler:
    """sampler(frames (B, L+1, F) normalized, n, generator, steps) -> {step: (n, B, S, h_dim)} normalized draws of a
    diffusion model, H^1 and H^0 from the same chains; steps (0,) or (0, 1). ``backend`` names what runs them:
    "eager" the model's reference loop (said in a log line, once per process), else the backend asked for ("auto"
    resolved to the one taken)."""

    def __init__(self, model, backend: str = "auto", lowering: str | None = None, threads: int | None = None):
        if backend == "eager":
            if lowering is not None:
                raise ValueError(f"lowering={lowering!r} needs a fast-sampler backend; backend='eager' runs the "
                                 "model's reference loop, which has none (lowering=None)")
            self._fast, self.backend, self.model = None, "eager", model
        else:
            self._fast = FastDraws(model, backend, lowering, threads)
            self.backend = self._fast.backend
        if self._fast is None and not _STATED:  # backend auto states its own choice (backends.auto)
            _STATED.add("eager")
            log.info("diffusion draws: the model's own reverse process (backend eager)")

    def __call__(self, frames, n: int, generator, steps: tuple = (0,)) -> dict:
        if self._fast is None:
            return reference_draws(self.model, frames, n, generator, steps)
        return self._fast(frames, n, generator, steps)
