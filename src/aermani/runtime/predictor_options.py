"""How an evaluation runs a checkpoint's predictor: the schema of the predictor group (conf/predictor), one node for
the open and the closed loop alike. Plain Python: read by the config schemas before torch is imported."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Optional

from aermani.conventions import to_plain


@dataclass
class PredictorOptions:
    """Options of runtime.online.OnlinePredictor (closed loop) and runtime.batch.BatchPredictor (open loop).

    The open loop draws diffusion samples through the same backend, lowering and sampler as the closed loop flies
    (runtime/batch.py); there backend=eager is the model's reference loop (model.sample), the same noise, the slow
    path. The guards and output_step / n_samples apply to the closed loop only (docs/design.md §7)."""

    output_step: Optional[int] = None  # diffusion: null = the model's default (1, the paper's H^1) | 0 (H^0)
    n_samples: int = 1  # closed loop: H_hat is the average of this many draws
    # auto (the fastest here: native where a C++ compiler builds it, else torchscript; one log line says which) |
    # eager | torchscript | compile | onnx | native; diffusion only; accel=off sets eager (aermani.accel.switch)
    backend: str = "auto"
    lowering: Optional[str] = None  # null (the backend's own) | dense | taps (taps with compile: minutes, once)
    inference: Optional[str] = None  # diffusion: null (the checkpoint's sampler) | ddpm | ddim, the same weights
    inference_steps: Optional[int] = None  # diffusion: null (the checkpoint's K) | 1..K reverse steps
    # input guard: normalized frame features clipped to +-this many training std (closed-loop commands can lie far
    # outside the training distribution; docs/decisions.md); null: no clip
    clip_frames_std: Optional[float] = 4.0
    clip_h_std: Optional[float] = None  # output guard: H_hat clipped to the training mean +- this many std per row

    def online_kwargs(self) -> dict:
        """OnlinePredictor's keyword arguments: the options that are set (null leaves the predictor's own default)."""
        return {k: v for k, v in asdict(self).items() if v is not None}

    def batch_kwargs(self) -> dict:
        """BatchPredictor's keyword arguments (the open loop's draws)."""
        return {"backend": self.backend, "lowering": self.lowering, "inference": self.inference,
                "inference_steps": self.inference_steps}

    @classmethod
    def from_cfg(cls, node) -> "PredictorOptions":
        return node if isinstance(node, cls) else cls(**to_plain(node))
