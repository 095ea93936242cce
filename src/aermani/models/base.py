"""The one contract every residual model honours (docs/design.md §6).

All tensors here are in *normalized* units; the Normalizer travels beside the model in every
checkpoint and the predictor (aermani.runtime) converts to physical units.

frames : (B, L+1, frame_dim)  frame j = (zeta_j, tau_{j-1}); the last frame is "now" (zeta_t, tau_{t-1})
H      : (B, S, h_dim)        H_t .. H_{t+S-1}
The widths are the vehicle's (aermani.vehicle: frame_dim = 3(6+n), h_dim = 6+n), carried by the WindowSpec.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, is_dataclass

import torch
from torch import nn

from aermani.conventions import dataclass_from_dict
from aermani.models.registry import MODELS, class_path, config_class, load_attribute
from aermani.models.window import WindowConfig
from aermani.vehicle import BASE_DIM


@dataclass(frozen=True)
class WindowSpec:
    """The window every model sees (docs/design.md §4): the chosen sizes and the vehicle's widths."""

    history: int = WindowConfig.history
    horizon: int = WindowConfig.horizon
    # The vehicle's widths (Vehicle.window_dims()): no default, a model is built for the data it will see.
    frame_dim: int = field(kw_only=True)  # 3 (6+n): chi, chi_dot, tau_prev
    h_dim: int = field(kw_only=True)  # 6+n
    # Oracle inputs appended to each frame (data.oracle_inputs: the regime given outright, for reference rows); 0
    # for every model that must infer the regime.
    extra_dim: int = field(default=0, kw_only=True)

    @classmethod
    def from_cfg(cls, window, **widths) -> "WindowSpec":
        """From the window group's node (or any mapping with history and horizon) and the data's widths
        (data.config.window_dims, Vehicle.window_dims)."""
        return cls(history=int(window["history"]), horizon=int(window["horizon"]), **widths)

    def __post_init__(self):
        if int(self.history) < 1:
            raise ValueError(f"history L must be >= 1, got L={self.history}")
        if int(self.horizon) < 1:
            raise ValueError(f"horizon S must be >= 1, got S={self.horizon}")
        if (int(self.h_dim) < BASE_DIM or int(self.extra_dim) < 0
                or int(self.frame_dim) != 3 * int(self.h_dim) + int(self.extra_dim)):
            raise ValueError(f"frame_dim={self.frame_dim}, h_dim={self.h_dim}, extra_dim={self.extra_dim}: need "
                             f"h_dim = 6+n >= 6 (chi's width) and frame_dim = 3 h_dim + extra_dim (chi, chi_dot, "
                             f"tau_prev, then the oracle inputs)")

    @property
    def chi_dim(self) -> int:
        return int(self.h_dim)

    def as_dict(self) -> dict:
        return asdict(self)


class ResidualModel(nn.Module):
    """Base class. A model is built from ``(spec, config)``, its config dataclass (models/registry.py), and keeps the
    config as a JSON-able dict in ``self.config``, which the artifact stores, so ``build_model(name, spec,
    **config)`` rebuilds it from a checkpoint alone."""

    name: str = "base"
    probabilistic: bool = False  # True: sample() draws from a predictive distribution
    is_diffusion: bool = False  # True: a denoiser + scheduler the runtime's fast sampler can run
    trainable: bool = True  # False: fitted in closed form by prepare(); no optimizer steps
    use_ema: bool = False  # evaluate with an exponential moving average of the weights
    # config keys that choose how the same function is computed, not which one: a run may resume with another value
    execution_keys: tuple[str, ...] = ()
    # execution-key values an export (runtime/export.py) computes with: ops that trace and that ONNX has
    export_options: dict = {}

    def __init__(self, spec: WindowSpec, config=None):
        super().__init__()
        self.spec = spec
        self.config = asdict(config) if is_dataclass(config) else dict(config or {})

    # -- training ---------------------------------------------------------------------------
    def set_frame_stats(self, frame_mean: torch.Tensor, frame_std: torch.Tensor) -> None:
        """Called before prepare() with the Normalizer's frame statistics, for models whose features need
        physical units (sysid's sin/cos of angles). Default: not needed."""

    def prepare(self, frames: torch.Tensor, H: torch.Tensor, num_train: int, tau: torch.Tensor | None = None) -> None:
        """Called once before training with a subset of the training windows (normalized)
        and the total number of training windows (and, for an affine model, their commands tau). Closed-form models
        fit here."""

    def loss(self, frames: torch.Tensor, H: torch.Tensor) -> dict[str, torch.Tensor]:
        """Training objective; returns a dict holding at least 'loss'."""
        raise NotImplementedError

    # -- inference --------------------------------------------------------------------------
    def predict(self, frames: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """Point estimate of H over the horizon: (B, S, h_dim)."""
        raise NotImplementedError

    def predict_first(self, frames: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """H_t alone (B, h_dim), the step the controller consumes. Default: predict()'s first step; a model whose
        later horizon steps cost extra passes (autoregressive) computes only this one."""
        return self.predict(frames, generator)[:, 0]

    def sample(self, frames: torch.Tensor, n: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """n draws of the horizon: (n, B, S, h_dim). Deterministic models repeat predict()."""
        return self.predict(frames, generator).unsqueeze(0).expand(n, -1, -1, -1)

    def predictive_std(self, frames: torch.Tensor) -> torch.Tensor | None:
        """Analytic predictive std (B, S, h_dim) where the model has one (GP), else None."""
        return None

    # -- the control-affine form (model.config.residual=affine, models/residual_form.py) -----------------------
    @property
    def affine(self) -> bool:
        """H_hat = a(window) + B(window) tau_t: predict, loss and prepare then take ``tau`` (B, S, h_dim), the
        normalized commands tau_t..tau_{t+S-1}, which a and B never see."""
        return self.config.get("residual", "plain") == "affine"

    def affine_terms(self, frames: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(a (B, S, h_dim), B (B, S, h_dim, h_dim)) in normalized units; affine models only."""
        raise NotImplementedError(f"model {self.name!r} has no control-affine form")


MODEL_REGISTRY = {name: paths[0] for name, paths in MODELS.items()}


def model_class(name: str) -> type[ResidualModel]:
    """Import a model's module only when that model is chosen."""
    return load_attribute(class_path(name))


def build_config(name: str, **config):
    """Model ``name``'s config dataclass from keyword values; an unknown key is refused naming the allowed ones."""
    return dataclass_from_dict(config_class(name), config, f"model.config of {name}")


def build_model(name: str, spec: WindowSpec, **config) -> ResidualModel:
    return model_class(name)(spec, build_config(name, **config))
