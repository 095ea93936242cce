"""Linear floor: closed-form ridge regression from the window to the horizon H_t..H_{t+S-1}.

inputs="frame" : the current frame (zeta_t, tau_{t-1}) (24 features), the same information as MLP, GP, SysID.
inputs="window": all L+1 frames flattened ((L+1) * 24 features), the information of GPT-2 and the regime model.

Fitted once in prepare() (trainable=False) on the normalized windows it is given, in float64, by the normal
equations with an unpenalized intercept: minimize mean ||y - W x - b||^2 + alpha ||W||^2 (alpha per window, so
its meaning does not change with the dataset size). The training module streams up to ``prepare_windows`` windows
to prepare_blocks() in blocks of ``fit_block`` (LinearConfig: the normal equations summed over the blocks);
conf/model/linear.yaml sets prepare_windows above the paper's and 10x's training-set sizes, so the fit sees every
training window there and a uniform random million at 100x.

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

    def prepare(self, frames: torch.Tensor, H: torch.Tensor, num_train: int, tau: torch.Tensor | None = None) -> None:
        self.prepare_blocks(lambda: iter([(frames, H, tau)]), num_train)

    def prepare_blocks(self, blocks, num_train: int) -> None:
        """The fit over windows given block by block (``blocks()``: a fresh iterator of (frames, H, tau or None), the
        same windows each call; LinearConfig.fit_block says how many the training module puts in a block)."""
        S, D = self.spec.horizon, self.spec.h_dim
        dev = self.weight.device

        def design():  # per block: one (features, targets) pair per ridge solve
            for frames, H, tau in blocks():
                frames, H = frames.to(dev), H.to(dev)
                x = self.features(frames).double()
                if not self.affine:
                    yield [(x, H[:, :S].flatten(1).double())]
                else:
                    tau = check_tau(None if tau is None else tau.to(dev), frames, S, D).double()
                    yield [(torch.cat([x, tau[:, k]], 1), H[:, k].double()) for k in range(S)]

        solved = self._ridge(design)
        n_x = self.weight.shape[0]
        if not self.affine:
            w, b = solved[0]
        else:
            w, b = torch.zeros_like(self.weight, dtype=torch.float64), torch.zeros_like(self.bias, dtype=torch.float64)
            for k, (wk, bk) in enumerate(solved):  # step k: the features and tau_{t+k}
                w[:, k * D:(k + 1) * D], b[k * D:(k + 1) * D] = wk[:n_x], bk
                self.slope[k].copy_(wk[n_x:].T.to(self.slope))
        self.weight.copy_(w.to(self.weight))
        self.bias.copy_(b.to(self.bias))
        self.fitted.fill_(True)

    def _ridge(self, design) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """[(w, b)] per pair of ``design()``'s blocks, each minimizing mean ||y - x w - b||^2 + alpha ||w||^2, float64,
        from the centred normal equations summed over the blocks: a first pass for the means, a second for the
        cross-products (one block: no second pass, and exactly the one-shot solve)."""
        n, sums, blocks, last = 0, None, 0, None
        for pairs in design():
            sums = [(0.0, 0.0)] * len(pairs) if sums is None else sums
            sums = [(sx + x.sum(0), sy + y.sum(0)) for (sx, sy), (x, y) in zip(sums, pairs)]
            n, blocks, last = n + len(pairs[0][0]), blocks + 1, pairs
        if n == 0:
            raise ValueError("linear model needs at least one training window to fit")
        if blocks == 1:
            means = [(x.mean(0), y.mean(0)) for x, y in last]
        else:
            means, last = [(sx / n, sy / n) for sx, sy in sums], None
        grams = [[0.0, 0.0] for _ in means]
        for pairs in ([last] if blocks == 1 else design()):
            for g, (xm, ym), (x, y) in zip(grams, means, pairs):
                xc = x - xm
                g[0], g[1] = g[0] + xc.T @ xc, g[1] + xc.T @ (y - ym)
        out = []
        for i, ((xm, ym), (xx, xy)) in enumerate(zip(means, grams)):
            gram, rhs = xx / float(n), xy / float(n)
            if self.config["alpha"] > 0:
                w = torch.linalg.solve(gram + self.config["alpha"] * torch.eye(len(gram), dtype=gram.dtype), rhs)
            elif blocks == 1:  # no ridge: least squares on the windows, which also copes with collinear inputs
                x, y = last[i]
                w = torch.linalg.lstsq(x - xm, y - ym).solution
            else:  # no ridge over several blocks: least squares on the normal equations
                w = torch.linalg.lstsq(gram, rhs).solution
            out.append((w, ym - xm @ w))
        return out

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
