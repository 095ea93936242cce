"""Linear floor: closed-form ridge regression from the window to the horizon H_t..H_{t+S-1}.

inputs="frame" : the current frame (zeta_t, tau_{t-1}) (24 features), the same information as MLP, GP, SysID.
inputs="window": all L+1 frames flattened ((L+1) * 24 features), the information of GPT-2 and the regime model.

Fitted once in prepare() (trainable=False) on the normalized windows it is given, in float64, by the normal
equations with an unpenalized intercept: minimize mean ||y - W x - b||^2 + alpha ||W||^2 (alpha per window, so
its meaning does not change with the dataset size). The training CLI passes up to ``prepare_windows`` windows;
conf/model/linear.yaml sets that above the training-set size so the fit sees every training window.
"""

from __future__ import annotations

import torch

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

    def features(self, frames: torch.Tensor) -> torch.Tensor:
        want = (self.spec.history + 1, self.spec.frame_dim)
        if frames.dim() != 3 or tuple(frames.shape[1:]) != want:
            raise ValueError(f"frames must have shape (B, {want[0]}, {want[1]}), got {tuple(frames.shape)}")
        return frames[:, -1] if self.config["inputs"] == "frame" else frames.flatten(1)

    def prepare(self, frames: torch.Tensor, H: torch.Tensor, num_train: int) -> None:
        x = self.features(frames).double()
        y = H[:, : self.spec.horizon].flatten(1).double()
        if len(x) == 0:
            raise ValueError("linear model needs at least one training window to fit")
        x_mean, y_mean = x.mean(0), y.mean(0)
        xc, yc = x - x_mean, y - y_mean
        n = float(len(x))
        gram = xc.T @ xc / n
        if self.config["alpha"] > 0:
            w = torch.linalg.solve(gram + self.config["alpha"] * torch.eye(len(gram), dtype=gram.dtype), xc.T @ yc / n)
        else:  # no ridge: least squares, which also copes with collinear inputs
            w = torch.linalg.lstsq(xc, yc).solution
        self.weight.copy_(w.to(self.weight))
        self.bias.copy_((y_mean - x_mean @ w).to(self.bias))
        self.fitted.fill_(True)

    def predict(self, frames: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        h = self.features(frames) @ self.weight.to(frames) + self.bias.to(frames)
        return h.view(-1, self.spec.horizon, self.spec.h_dim)

    def loss(self, frames: torch.Tensor, H: torch.Tensor) -> dict[str, torch.Tensor]:
        # Closed-form model: the loss is a validation metric only (no parameters to step).
        mse = torch.mean((self.predict(frames) - H) ** 2)
        return {"loss": mse, "mse": mse}
