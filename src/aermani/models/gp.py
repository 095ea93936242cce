"""GP baseline (Torrente et al. 2021 style): a sparse variational GP (GPyTorch SVGP) from the
current frame (zeta_t, tau_{t-1}) (24-D) to H_t, one independent GP per H component.

Horizon choice: the GP models H_t only (8 outputs) and repeats it across the S horizon steps.
Modelling all S*8 outputs would multiply the inducing-point cost by S for targets that differ
little over 80 ms; the runtime consumes H_t only.

Training is the minibatch ELBO, whose KL term needs the training-set size: prepare() stores it
(``num_data`` buffer, so it travels in the state_dict) and seeds the inducing points by k-means
on a subset of training inputs.
"""

from __future__ import annotations

import math

import gpytorch
import torch

from aermani.models.base import ResidualModel, WindowSpec
from aermani.models.gp_config import GPConfig

def _kmeans(x: torch.Tensor, k: int, iters: int, generator: torch.Generator) -> torch.Tensor:
    """Plain Lloyd iterations; empty clusters keep their previous centre."""
    centres = x[torch.randperm(x.shape[0], generator=generator)[:k].to(x.device)].clone()
    for _ in range(iters):
        assign = torch.cdist(x, centres).argmin(1)
        sums = torch.zeros_like(centres).index_add_(0, assign, x)
        counts = torch.bincount(assign, minlength=k).unsqueeze(1)
        centres = torch.where(counts > 0, sums / counts.clamp_min(1), centres)
    return centres


class _SVGP(gpytorch.models.ApproximateGP):
    def __init__(self, num_tasks: int, num_inducing: int, dim: int, kernel: str):
        inducing = torch.randn(num_tasks, num_inducing, dim)
        q_u = gpytorch.variational.CholeskyVariationalDistribution(num_inducing, batch_shape=torch.Size([num_tasks]))
        strategy = gpytorch.variational.IndependentMultitaskVariationalStrategy(
            gpytorch.variational.VariationalStrategy(self, inducing, q_u, learn_inducing_locations=True),
            num_tasks=num_tasks,
        )
        super().__init__(strategy)
        batch = torch.Size([num_tasks])
        self.mean_module = gpytorch.means.ConstantMean(batch_shape=batch)
        if kernel == "rbf":
            base = gpytorch.kernels.RBFKernel(ard_num_dims=dim, batch_shape=batch)
        else:
            base = gpytorch.kernels.MaternKernel(nu={"matern12": 0.5, "matern32": 1.5, "matern52": 2.5}[kernel],
                                                 ard_num_dims=dim, batch_shape=batch)
        # Inputs are standardized: a lengthscale ~ sqrt(dim)/2 starts the kernel neither flat nor spiky.
        base.lengthscale = torch.full_like(base.lengthscale, 0.5 * math.sqrt(dim))
        self.covar_module = gpytorch.kernels.ScaleKernel(base, batch_shape=batch)

    def forward(self, x):
        return gpytorch.distributions.MultivariateNormal(self.mean_module(x), self.covar_module(x))


class GPResidual(ResidualModel):
    name = "gp"
    probabilistic = True

    def __init__(self, spec: WindowSpec, config: GPConfig | None = None):
        config = config or GPConfig()
        super().__init__(spec, config)
        num_inducing, kernel, noise_init = config.num_inducing, config.kernel, config.noise_init
        self.gp = _SVGP(spec.h_dim, int(num_inducing), spec.frame_dim, kernel)
        # rank=0, no global noise: one independent noise variance per H component.
        self.likelihood = gpytorch.likelihoods.MultitaskGaussianLikelihood(
            num_tasks=spec.h_dim, rank=0, has_global_noise=False)
        self.likelihood.task_noises = torch.full((spec.h_dim,), float(noise_init))
        self.register_buffer("num_data", torch.tensor(0.0))

    # -- training ---------------------------------------------------------------------------
    def prepare(self, frames: torch.Tensor, H: torch.Tensor, num_train: int) -> None:
        if int(num_train) < 1:
            raise ValueError(f"num_train must be >= 1, got {num_train}")
        self.num_data.fill_(float(num_train))
        x = frames[:, -1].detach().float()
        g = torch.Generator().manual_seed(self.config["seed"])
        m = self.config["num_inducing"]
        if x.shape[0] <= m:  # too few windows: repeat them with a little jitter
            idx = torch.randint(0, x.shape[0], (m,), generator=g)
            z = x[idx.to(x.device)] + 0.01 * torch.randn(m, x.shape[1], generator=g).to(x)
        elif self.config["inducing_init"] == "kmeans":
            z = _kmeans(x, m, self.config["kmeans_iters"], g)
        else:
            z = x[torch.randperm(x.shape[0], generator=g)[:m].to(x.device)]
        ip = self.gp.variational_strategy.base_variational_strategy.inducing_points
        with torch.no_grad():
            ip.copy_(z.unsqueeze(0).expand_as(ip))

    def loss(self, frames: torch.Tensor, H: torch.Tensor) -> dict[str, torch.Tensor]:
        if self.num_data.item() <= 0:
            raise ValueError("GPResidual.prepare(frames, H, num_train) must be called before loss(): "
                             "the ELBO needs num_train")
        mll = gpytorch.mlls.VariationalELBO(self.likelihood, self.gp, num_data=int(self.num_data.item()))
        out = self.gp(frames[:, -1])
        loss = -mll(out, H[:, 0])
        return {"loss": loss, "mse": torch.mean((out.mean.detach() - H[:, 0]) ** 2)}

    # -- inference --------------------------------------------------------------------------
    def _predictive(self, frames: torch.Tensor):
        """Marginal predictive mean and variance (incl. observation noise) of H_t: (B, 8) each."""
        pred = self.likelihood(self.gp(frames[:, -1]))
        return pred.mean, pred.variance

    def _repeat(self, x: torch.Tensor) -> torch.Tensor:
        return x.unsqueeze(-2).expand(*x.shape[:-1], self.spec.horizon, x.shape[-1])

    def predict(self, frames: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        return self._repeat(self._predictive(frames)[0])

    def predictive_std(self, frames: torch.Tensor) -> torch.Tensor:
        return self._repeat(self._predictive(frames)[1].clamp_min(0).sqrt())

    def sample(self, frames: torch.Tensor, n: int, generator: torch.Generator | None = None) -> torch.Tensor:
        # Independent windows are scored independently, so per-window marginals suffice; one draw of
        # H_t is held across the horizon, consistent with predict().
        mean, var = self._predictive(frames)
        eps = torch.randn((n, *mean.shape), generator=generator, device=mean.device, dtype=mean.dtype)
        return self._repeat(mean + var.clamp_min(0).sqrt() * eps)
