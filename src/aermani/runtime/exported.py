"""The self-contained modules an export writes (runtime/export.py): physical frames in, physical H out, the normalizer
inside, nothing of aermani needed to run them.

ExportedDiffusion  frames + explicit noise -> H^0 or H^1 of the reverse process (the diffusion models): the encoder,
                   the dense-lowered denoiser and the sampler constants; scripted.
ExportedPoint      frames -> the model's point estimate (its predict(): mlp, gpt2, linear, sysid, the GP's predictive
                   mean) with the model's export_options; traced.
"""

from __future__ import annotations

import copy

import torch
from torch import nn
from torch.nn.utils import parametrize

from aermani.accel.sampler import DenseCore

NORMALIZER_BUFFERS = ("frame_mean", "frame_std", "h_mean", "h_std")


class _Sizes(nn.Module):
    """The normalizer as buffers and the sizes a user of the file reads (horizon, history, h_dim, model_name, the
    meta as JSON)."""

    def __init__(self, model, normalizer, meta_json: str):
        super().__init__()
        for k in NORMALIZER_BUFFERS:
            self.register_buffer(k, getattr(normalizer, k).detach().float().clone())
        self.horizon = int(model.spec.horizon)
        self.history = int(model.spec.history)
        self.h_dim = int(model.spec.h_dim)
        self.model_name = str(model.name)
        self.meta_json = meta_json


class ExportedDiffusion(_Sizes):
    """Physical frames + explicit noise -> physical H; TorchScript-able."""

    def __init__(self, model, normalizer, meta_json: str = "{}"):
        super().__init__(model, normalizer, meta_json)
        self.core = DenseCore(model).eval()
        self.n_noise = int(self.core.n_noise)
        self.n_steps = int(self.core.n_steps)

    def forward(self, frames: torch.Tensor, noise: torch.Tensor, final_step: int = 0) -> torch.Tensor:
        if final_step < 0 or final_step > 1:
            raise ValueError("final_step must be 0 (H^0) or 1 (H^1)")
        if noise.dim() != 4 or noise.shape[0] != self.n_noise or noise.shape[1] != frames.shape[0]:
            raise ValueError("noise must have shape (n_noise, B, S, h_dim)")
        f = (frames - self.frame_mean) / self.frame_std
        return self.core(f, noise, final_step) * self.h_std + self.h_mean


def plain_copy(model: nn.Module) -> nn.Module:
    """An eval-mode copy of `model` whose parametrized weights (mlp's spectral norm) are plain tensors: the values the
    parametrizations compute in eval mode, which a trace then holds instead of the ops computing them (vdot, which
    ONNX lacks). Nothing requires grad: the file's outputs are plain tensors."""
    m = copy.deepcopy(model).eval().requires_grad_(False)
    for module in list(m.modules()):
        if parametrize.is_parametrized(module):
            # parametrize gave the module a class of its own, which the copy shares with `model`'s module and which
            # removing a parametrization edits: the copy gets its own first
            cls = type(module)
            module.__class__ = type(cls.__name__, cls.__bases__, dict(cls.__dict__))
            for name in list(module.parametrizations):
                parametrize.remove_parametrizations(module, name, leave_parametrized=True)
    return m


class ExportedPoint(_Sizes):
    """Physical frames (B, L+1, 3 D) -> the point estimate of H (B, S, D), physical, on a plain_copy of the model; to
    be traced (call it once first: a model may build what it caches in eval mode, the GP's predictive-mean terms,
    which the trace then holds as constants)."""

    def __init__(self, model, normalizer, meta_json: str = "{}"):
        super().__init__(model, normalizer, meta_json)
        self.model = plain_copy(model)
        self.model.config.update(model.export_options)  # execution keys: the same function

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        f = (frames - self.frame_mean) / self.frame_std
        return self.model.predict(f) * self.h_std + self.h_mean


class TracedPoint(nn.Module):
    """A traced ExportedPoint with its sizes and meta as attributes, as ExportedDiffusion has them; scriptable."""

    def __init__(self, traced, point: ExportedPoint):
        super().__init__()
        self.traced = traced
        self.horizon, self.history, self.h_dim = point.horizon, point.history, point.h_dim
        self.model_name, self.meta_json = point.model_name, point.meta_json

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        return self.traced(frames)
