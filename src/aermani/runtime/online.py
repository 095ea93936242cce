"""The online residual predictor the controller calls (paper Algorithm 1, docs/design.md §7).

A rolling buffer of the last L+1 frames (chi_j, chi_dot_j, tau_{j-1}) in physical units feeds the model (widths:
the checkpoint's vehicle, 6+n each);
``estimate()`` returns the first element H_t of the predicted horizon, zeros until the buffer is full. A
control-affine model (``affine``: model.config.residual=affine) answers ``estimate_affine()`` instead: (a, B) of
H_hat_t = a + B tau_t in physical units, tau_t left to the controller to solve (control/affine_command.py).
No Lightning or Hydra here: this is the hot path.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from aermani.accel.sampler import FastDiffusionSampler
from aermani.errors import UserError
from aermani.runtime.artifact import Artifact, load_artifact


class OnlinePredictor:
    """Args:
        artifact: an Artifact or a path to a checkpoint.
        output_step: diffusion only; 1 hands the paper's H^1 (iterate before the last denoise) to the
            controller, 0 the fully denoised H^0. None: the model's default (1, as in Algorithm 1).
        n_samples: diffusion/GP: average this many samples (drawn as one batch).
        seed: seeds the sampling noise, so a closed-loop trial is reproducible.
        backend: diffusion only; the fast sampler's backend (accel.sampler.backends.BACKENDS): "auto" (the fastest here:
            native where a C++ compiler builds it), "eager", "torchscript", "compile", "onnx" or "native".
        lowering: diffusion only; None (the backend's own), "dense" or "taps" (with "compile": minutes to compile).
        clip_frames_std: None, or clip every normalized frame feature to +-this many training std before the model
            sees it (an input guard: closed-loop commands can lie far outside the training distribution).
        clip_h_std: None, or clip H_hat to the training mean +- this many std per row (an output guard).
        inference, inference_steps: diffusion only; another reverse process for the same weights ("ddpm" or
            "ddim", steps in [1, K]); None keeps the checkpoint's (Artifact.with_inference).
    """

    def __init__(self, artifact, output_step: int | None = None, n_samples: int = 1, seed: int = 0,
                 backend: str = "auto", clip_frames_std: float | None = None, clip_h_std: float | None = None,
                 lowering: str | None = None, inference: str | None = None, inference_steps: int | None = None):
        if not isinstance(artifact, Artifact):
            artifact = load_artifact(artifact)
        artifact = artifact.with_inference(inference, inference_steps)
        if artifact.spec.extra_dim:
            raise UserError(f"this checkpoint's model reads {artifact.spec.extra_dim} oracle input(s) per frame "
                            "(data.oracle_inputs): a reference for open-loop scoring, not a predictor a vehicle can "
                            "fly (no flight measures them)")
        self.artifact = artifact
        self.model = artifact.model.eval()
        self.normalizer = artifact.normalizer
        self.window = artifact.spec.history + 1
        is_diffusion = self.model.is_diffusion
        if not is_diffusion and (output_step is not None or backend not in ("auto", "eager") or lowering is not None):
            raise ValueError(
                f"output_step={output_step}, backend={backend!r} and lowering={lowering!r} are diffusion-only "
                f"options; model {self.model.name!r} takes output_step=None, backend='auto' or 'eager', lowering=None"
            )
        if n_samples < 1:
            raise ValueError(f"n_samples must be >= 1, got {n_samples}")
        for name, v in (("clip_frames_std", clip_frames_std), ("clip_h_std", clip_h_std)):
            if v is not None and not float(v) > 0:
                raise ValueError(f"{name} must be None or > 0 (training std), got {v}")
        if self.model.affine and clip_h_std is not None:
            raise ValueError(f"clip_h_std={clip_h_std}: an affine model's H_hat is solved with the command in the "
                             "controller, not predicted; use null (clip_frames_std still guards its inputs)")
        self.clip_frames_std = None if clip_frames_std is None else float(clip_frames_std)
        self.clip_h_std = None if clip_h_std is None else float(clip_h_std)
        self.output_step = 1 if (is_diffusion and output_step is None) else output_step
        self.n_samples = int(n_samples)
        self.generator = torch.Generator().manual_seed(int(seed))
        self._seed = int(seed)
        self._sampler = (FastDiffusionSampler(self.model, batch=self.n_samples, backend=backend,
                                              final_step=self.output_step, lowering=lowering) if is_diffusion else None)
        self.chi_dim = artifact.spec.chi_dim
        self._buffer = np.zeros((self.window, artifact.spec.frame_dim), dtype=np.float32)
        self._count = 0
        self.last_latency_s = 0.0

    @property
    def affine(self) -> bool:
        return self.model.affine

    @property
    def ready(self) -> bool:
        return self._count >= self.window

    def reset(self) -> None:
        self._count = 0
        self._buffer[:] = 0.0
        self.generator.manual_seed(self._seed)

    def push(self, chi, chi_dot, tau_prev) -> None:
        frame = np.concatenate([np.asarray(chi, dtype=np.float32).ravel(),
                                np.asarray(chi_dot, dtype=np.float32).ravel(),
                                np.asarray(tau_prev, dtype=np.float32).ravel()])
        if frame.shape[0] != self._buffer.shape[1]:
            d = self.chi_dim
            raise ValueError(
                f"frame width {frame.shape[0]} does not match the expected {self._buffer.shape[1]} "
                f"(chi {d} + chi_dot {d} + tau {d}: vehicle {self.artifact.vehicle.name!r})"
            )
        self._buffer[:-1] = self._buffer[1:]
        self._buffer[-1] = frame
        self._count += 1

    def _frames(self) -> torch.Tensor:
        frames = self.normalizer.normalize_frames(torch.from_numpy(self._buffer)).unsqueeze(0)
        if self.clip_frames_std is not None:
            frames = frames.clamp(-self.clip_frames_std, self.clip_frames_std)
        return frames

    @torch.inference_mode()
    def estimate_affine(self) -> tuple[np.ndarray, np.ndarray]:
        """(a (D,), B (D, D)) physical of H_hat_t = a + B tau_t; zeros until the buffer is full."""
        if not self.model.affine:
            raise ValueError(f"estimate_affine: model {self.model.name!r} is plain (model.config.residual=plain); "
                             "call estimate()")
        d = self.chi_dim
        if not self.ready:
            return np.zeros(d), np.zeros((d, d))
        from aermani.models.affine import physical

        start = time.perf_counter()
        a_n, B_n = self.model.affine_terms(self._frames())
        a, B = physical(a_n[0, 0], B_n[0, 0], self.normalizer)
        self.last_latency_s = time.perf_counter() - start
        return a.numpy().astype(np.float64), B.numpy().astype(np.float64)

    @torch.inference_mode()
    def estimate(self) -> np.ndarray:
        if self.model.affine:
            raise ValueError("an affine model (model.config.residual=affine) answers estimate_affine(): H_hat_t "
                             "depends on the command tau_t the controller solves for")
        if not self.ready:
            return np.zeros(self.chi_dim)
        start = time.perf_counter()
        frames = self._frames()
        if self._sampler is not None:
            batch = frames.expand(self.n_samples, -1, -1)
            H_n = self._sampler(batch, generator=self.generator, final_step=self.output_step).mean(0)[0]
        elif self.model.probabilistic and self.n_samples > 1:
            H_n = self.model.sample(frames, self.n_samples, self.generator).mean(0)[0, 0]
        else:
            H_n = self.model.predict_first(frames, self.generator)[0]
        if self.clip_h_std is not None:
            H_n = H_n.clamp(-self.clip_h_std, self.clip_h_std)
        H_t = self.normalizer.denormalize_h(H_n).numpy().astype(np.float64)
        self.last_latency_s = time.perf_counter() - start
        return H_t

