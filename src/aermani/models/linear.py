"""Linear floor: closed-form ridge regression from the window to the horizon H_t..H_{t+S-1}.

inputs="frame" : the current frame (zeta_t, tau_{t-1}) (24 features), the same information as MLP, GP, SysID.
inputs="window": all L+1 frames flattened ((L+1) * 24 features), the information of GPT-2 and the regime model.

Fitted once in prepare() (trainable=False) on the normalized windows it is given, in float64, by the normal
equations with an unpenalized intercept: minimize mean ||y - W x - b||^2 + alpha ||W||^2 (alpha per window, so
its meaning does not change with the dataset size). The training CLI passes up to ``prepare_windows`` windows;
conf/model/linear.yaml sets that above the training-set size so the fit sees every training window.

residual="affine" (models/residual_form.py): horizon step k is fitted on the features and the logged command
tau_{t+k}, H_{t+k} = W_k x + b_k + C_k tau_{t+k}, one ridge solve per step with the same alpha on W_k and C_k; B = C_k
is then a fitted constant (``slope``, (S, D, D)), a the rest.
"""

from __future__ import annotations

import torch

from aermani.models.affine import check_tau, combine
from aermani.models.base import ResidualModel, WindowSpec
from aermani.models.linear_config import LinearConfig


class LinearResidual(ResidualModel):
    name = "linear"
    trainable = False

    def __init__(self, spec: WindowSpec, config: LinearConfig | None = None):
        config = config or LinearConfig()
        super().__init__(spec, config)
        n_in = spec.frame_dim * (spec.history + 1 if config.inputs == "window" else 1)
        self.register_buffer("weight", torch.zeros(n_in, spec.horizon * spec.h_dim))
        self.register_buffer("bias", torch.zeros(spec.horizon * spec.h_dim))
        self.register_buffer("fitted", torch.tensor(False))
        if self.affine:  # a plain model's weights stay what they were
            self.register_buffer("slope", torch.zeros(spec.horizon, spec.h_dim, spec.h_dim))

    def features(self, frames: torch.Tensor) -> torch.Tensor:
        want = (self.spec.history + 1, self.spec.frame_dim)
        if frames.dim() != 3 or tuple(frames.shape[1:]) != want:
            raise ValueError(f"frames must have shape (B, {want[0]}, {want[1]}), got {tuple(frames.shape)}")
        return frames[:, -1] if self.config["inputs"] == "frame" else frames.flatten(1)

    def _ridge(self, x: torch.Tensor, y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(w, b) minimizing mean ||y - x w - b||^2 + alpha ||w||^2, float64."""
        x_mean, y_mean = x.mean(0), y.mean(0)
        xc, yc = x - x_mean, y - y_mean
        n = float(len(x))
        gram = xc.T @ xc / n
        if self.config["alpha"] > 0:
            w = torch.linalg.solve(gram + self.config["alpha"] * torch.eye(len(gram), dtype=gram.dtype), xc.T @ yc / n)
        else:  # no ridge: least squares, which also copes with collinear inputs
            w = torch.linalg.lstsq(xc, yc).solution
        return w, y_mean - x_mean @ w

    def prepare(self, frames: torch.Tensor, H: torch.Tensor, num_train: int, tau: torch.Tensor | None = None) -> None:
        x = self.features(frames).double()
        if len(x) == 0:
            raise ValueError("linear model needs at least one training window to fit")
        S, D = self.spec.horizon, self.spec.h_dim
        if not self.affine:
            w, b = self._ridge(x, H[:, :S].flatten(1).double())
        else:
            tau = check_tau(tau, frames, S, D).double()
            w, b = torch.zeros_like(self.weight, dtype=x.dtype), torch.zeros_like(self.bias, dtype=x.dtype)
            for k in range(S):  # step k: the features and tau_{t+k}
                wk, b[k * D:(k + 1) * D] = self._ridge(torch.cat([x, tau[:, k]], 1), H[:, k].double())
                w[:, k * D:(k + 1) * D] = wk[:x.shape[1]]
                self.slope[k].copy_(wk[x.shape[1]:].T.to(self.slope))
        self.weight.copy_(w.to(self.weight))
        self.bias.copy_(b.to(self.bias))
        self.fitted.fill_(True)

    def _intercept(self, frames: torch.Tensor) -> torch.Tensor:
        h = self.features(frames) @ self.weight.to(frames) + self.bias.to(frames)
        return h.view(-1, self.spec.horizon, self.spec.h_dim)

    def affine_terms(self, frames: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if not self.affine:
            return super().affine_terms(frames)
        a = self._intercept(frames)
        return a, self.slope.to(frames).expand(len(a), -1, -1, -1)

    def predict(self, frames: torch.Tensor, generator: torch.Generator | None = None,
                tau: torch.Tensor | None = None) -> torch.Tensor:
        if not self.affine:
            return self._intercept(frames)
        tau = check_tau(tau, frames, self.spec.horizon, self.spec.h_dim)
        return combine(*self.affine_terms(frames), tau)

    def loss(self, frames: torch.Tensor, H: torch.Tensor, tau: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        # Closed-form model: the loss is a validation metric only (no parameters to step).
        mse = torch.mean((self.predict(frames, tau=tau) - H) ** 2)
        return {"loss": mse, "mse": mse}
