"""SysID baseline (SINDy-style sparse regression, Kaiser et al. 2018): H_t as a sparse linear
combination of a polynomial (degree <= 2 by default) and trigonometric library of the current
frame (zeta_t, tau_{t-1}), fitted once in prepare() by sequentially thresholded least squares
(pysindy's STLSQ on the library matrix; the SINDy ODE wrapper is not needed: the target H_t is
given, not a derivative to estimate). Predict evaluates the same library in torch; the
coefficients live in a buffer so the state_dict carries the fitted law. H_t is repeated over S.

Trig terms act on the angles: roll, pitch, yaw and the vehicle's (revolute) joints, chi[3:] (alpha1, alpha2 on
the simulated arm; none beyond the Euler angles on a bare quadrotor). Frames arrive normalized, so
call ``set_frame_stats(normalizer.frame_mean, normalizer.frame_std)`` before prepare() to take
sin/cos of physical radians (the stats are persistent buffers: they travel in the state_dict);
without it sin/cos act on the normalized values, still a valid but less physical basis.
"""

from __future__ import annotations

import itertools
import warnings

import numpy as np
import torch

from aermani.models.base import ResidualModel, WindowSpec
from aermani.models.sysid_config import SysIDConfig
from aermani.vehicle import BASE_NAMES


def angle_idx(spec: WindowSpec) -> tuple[int, ...]:
    """Frame indices of the angles: roll, pitch, yaw and every joint coordinate (chi[3:])."""
    return tuple(range(3, spec.chi_dim))


def frame_names(spec: WindowSpec) -> tuple[str, ...]:
    """Feature names of a frame: chi (joints as q1..qn: a model knows widths, not the vehicle), d chi, tau."""
    chi = (*BASE_NAMES, *(f"q{i + 1}" for i in range(spec.chi_dim - len(BASE_NAMES))))
    return (*chi, *(f"d{c}" for c in chi), *(f"tau{i + 1}" for i in range(spec.chi_dim)))


def _monomials(dim: int, degree: int) -> list[tuple[int, ...]]:
    """Index tuples of all monomials of total degree 1..degree (with repetition, sorted)."""
    return [c for d in range(1, degree + 1) for c in itertools.combinations_with_replacement(range(dim), d)]


class SysIDResidual(ResidualModel):
    name = "sysid"
    trainable = False

    def __init__(self, spec: WindowSpec, config: SysIDConfig | None = None):
        config = config or SysIDConfig()
        super().__init__(spec, config)
        degree, trig = config.degree, config.trig
        self._monos = _monomials(spec.frame_dim, int(degree))
        self._angles = angle_idx(spec)
        n_feat = 1 + len(self._monos) + (2 * len(self._angles) if trig else 0)
        self.register_buffer("coef", torch.zeros(n_feat, spec.h_dim))
        self.register_buffer("fitted", torch.tensor(False))
        # One (n_monomials, degree) gather table, padded with a column of ones, to build the library fast.
        deg = int(degree)
        table = torch.full((len(self._monos), deg), spec.frame_dim, dtype=torch.long)
        for r, m in enumerate(self._monos):
            table[r, : len(m)] = torch.tensor(m)
        self.register_buffer("_table", table, persistent=False)
        # Physical angle = normalized * std + mean; identity until set_frame_stats() is called.
        self.register_buffer("angle_mean", torch.zeros(len(self._angles)))
        self.register_buffer("angle_std", torch.ones(len(self._angles)))

    def set_frame_stats(self, frame_mean, frame_std) -> None:
        """Take the Normalizer's per-feature frame statistics (frame_dim,) so trig terms see radians."""
        mean, std = torch.as_tensor(frame_mean).flatten(), torch.as_tensor(frame_std).flatten()
        if mean.numel() != self.spec.frame_dim or std.numel() != self.spec.frame_dim:
            raise ValueError(f"frame stats must have {self.spec.frame_dim} entries, got {mean.numel()} and "
                             f"{std.numel()}")
        if bool(self.fitted):
            raise ValueError("set_frame_stats() must come before prepare(): the fitted law depends on them")
        self.angle_mean.copy_(mean[list(self._angles)])
        self.angle_std.copy_(std[list(self._angles)])

    def feature_names(self) -> list[str]:
        frame = frame_names(self.spec)
        names = ["1"] + ["*".join(frame[i] for i in m) for m in self._monos]
        if self.config["trig"]:
            names += [f"{f}({frame[i]})" for f in ("sin", "cos") for i in self._angles]
        return names

    def library(self, x: torch.Tensor) -> torch.Tensor:
        """Theta(x): (N, n_features) for current frames x (N, frame_dim)."""
        padded = torch.cat([x, torch.ones_like(x[:, :1])], dim=1)
        cols = [torch.ones_like(x[:, :1]), padded[:, self._table].prod(-1)]
        if self.config["trig"]:
            ang = x[:, list(self._angles)] * self.angle_std.to(x) + self.angle_mean.to(x)
            cols += [torch.sin(ang), torch.cos(ang)]
        return torch.cat(cols, dim=1)

    def prepare(self, frames: torch.Tensor, H: torch.Tensor, num_train: int) -> None:
        import pysindy  # only needed to fit

        theta = self.library(frames[:, -1].double()).cpu().numpy()
        y = H[:, 0].double().cpu().numpy()
        opt = pysindy.STLSQ(threshold=self.config["threshold"], alpha=self.config["alpha"],
                            max_iter=self.config["max_iter"])
        with warnings.catch_warnings():  # "eliminated all coefficients" for an H component is a valid outcome
            warnings.simplefilter("ignore", UserWarning)
            opt.fit(theta, y)
        coef = np.asarray(opt.coef_).T  # (n_features, h_dim)
        self.coef.copy_(torch.as_tensor(coef, dtype=self.coef.dtype))
        self.fitted.fill_(True)

    def predict(self, frames: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        h = self.library(frames[:, -1]) @ self.coef.to(frames)
        return h.unsqueeze(1).expand(-1, self.spec.horizon, -1)

    def loss(self, frames: torch.Tensor, H: torch.Tensor) -> dict[str, torch.Tensor]:
        # Closed-form model: the loss is a validation metric only (no parameters to step).
        mse = torch.mean((self.predict(frames) - H) ** 2)
        return {"loss": mse, "mse": mse}
