"""GP baseline (Torrente et al. 2021 style): a sparse variational GP (GPyTorch SVGP) from the
current frame (zeta_t, tau_{t-1}) (24-D) to H_t, one independent GP per H component.

Horizon choice: the GP models H_t only (8 outputs) and repeats it across the S horizon steps.
Modelling all S*8 outputs would multiply the inducing-point cost by S for targets that differ
little over 80 ms; the runtime consumes H_t only.

Training is the minibatch ELBO, whose KL term needs the training-set size: prepare() stores it
(``num_data`` buffer, so it travels in the state_dict) and seeds the inducing points by k-means
on a subset of training inputs.

Variational parameters (``variational``): "cholesky" is q(u) = N(m, L L^T) moved by the optimizer like any other
weight. "natural" keeps q(u) in natural parameters and moves them by natural-gradient steps (step ``ngd_lr``) taken
as soon as backward has accumulated their gradient, so the run's optimizer (Adam) moves only the kernel, mean,
noise and inducing-location parameters and skips the variational ones (their gradient is consumed). With a
Gaussian likelihood a natural-gradient step of size 1 on the full data is the optimal q(u) for the current
hyperparameters; on minibatches a smaller step (0.1) averages over batches. A state saved with "cholesky" loads
into a natural model as the same q(u).

Prediction in eval mode: with the hyperparameters and q(u) fixed, the predictive mean is
``c + k(x, Z) alpha`` with ``alpha = chol(K_ZZ)^-T m`` (whitened SVGP), so predict() caches alpha and the scaled
inducing inputs and computes one kernel row per window; the cache is keyed on the parameters' version counters,
so any in-place update (an optimizer step, load_state_dict) rebuilds it.
"""

from __future__ import annotations

import math

import gpytorch
import torch
from linear_operator.utils.cholesky import psd_safe_cholesky

from aermani.models.base import ResidualModel, WindowSpec
from aermani.models.gp_config import GPConfig
from aermani.models.gp_math import base_kernel, diagonal_elbo, kernels, optimal_q

_CHOL_KEYS = ("variational_mean", "chol_variational_covar")
_NAT_KEYS = ("natural_vec", "natural_mat")
_Q_PREFIX = "gp.variational_strategy.base_variational_strategy._variational_distribution."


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
    def __init__(self, num_tasks: int, num_inducing: int, dim: int, kernel: str, variational: str,
                 learn_inducing: bool):
        inducing = torch.randn(num_tasks, num_inducing, dim)
        q_class = (gpytorch.variational.NaturalVariationalDistribution if variational == "natural"
                   else gpytorch.variational.CholeskyVariationalDistribution)
        q_u = q_class(num_inducing, batch_shape=torch.Size([num_tasks]))
        strategy = gpytorch.variational.IndependentMultitaskVariationalStrategy(
            gpytorch.variational.VariationalStrategy(self, inducing, q_u, learn_inducing_locations=learn_inducing),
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

    @property
    def whitened(self) -> gpytorch.variational.VariationalStrategy:
        return self.variational_strategy.base_variational_strategy

    def forward(self, x):
        return gpytorch.distributions.MultivariateNormal(self.mean_module(x), self.covar_module(x))


def _refuse_ddp(variational: str) -> None:
    if torch.distributed.is_available() and torch.distributed.is_initialized() \
            and torch.distributed.get_world_size() > 1:
        raise RuntimeError(f"gp variational={variational} sets q(u) in one process; under DDP use "
                           "model.config.variational=cholesky")


class GPResidual(ResidualModel):
    name = "gp"
    probabilistic = True
    execution_keys = ("train_path",)  # the diagonal and reference ELBO are the same loss

    def __init__(self, spec: WindowSpec, config: GPConfig | None = None):
        config = config or GPConfig()
        super().__init__(spec, config)
        self.gp = _SVGP(spec.h_dim, config.num_inducing, spec.frame_dim, config.kernel, config.variational,
                        config.learn_inducing)
        # rank=0, no global noise: one independent noise variance per H component.
        self.likelihood = gpytorch.likelihoods.MultitaskGaussianLikelihood(
            num_tasks=spec.h_dim, rank=0, has_global_noise=False)
        self.likelihood.task_noises = torch.full((spec.h_dim,), config.noise_init)
        self.register_buffer("num_data", torch.tensor(0.0))
        self._mean_cache: tuple | None = None
        self._register_load_state_dict_pre_hook(self._from_cholesky_state)
        if config.variational == "natural":
            for p in self._natural_parameters():
                p.register_post_accumulate_grad_hook(self._natural_step)
        self._seen: list[tuple[torch.Tensor, torch.Tensor]] = []  # variational=optimal: the last training batches
        self._steps = 0  # training losses since prepare() or the load (variational=optimal's refresh rule)
        if config.variational == "optimal":  # q(u) is set in closed form, not by the optimizer
            q = self.gp.whitened._variational_distribution
            for k in _CHOL_KEYS:
                getattr(q, k).requires_grad_(False)

    def _natural_parameters(self) -> list[torch.nn.Parameter]:
        q = self.gp.whitened._variational_distribution
        return [getattr(q, k) for k in _NAT_KEYS]

    @torch.no_grad()
    def _natural_step(self, p: torch.Tensor) -> None:
        """theta <- theta + ngd_lr * natural gradient of the ELBO. The loss is the ELBO over num_data, and for
        natural parameters the gradient by the expectation parameters (what gpytorch's backward hands back) is the
        natural gradient, hence the factor num_data (gpytorch.optim.NGD's step, taken here so that one optimizer
        serves the rest). The gradient is then dropped: the optimizer skips parameters without one."""
        _refuse_ddp("natural")
        p.add_(p.grad, alpha=-self.config["ngd_lr"] * float(self.num_data))
        p.grad = None

    def _from_cholesky_state(self, state_dict, prefix, *args) -> None:
        """A state saved with variational=cholesky (mean m, factor L of S) loaded into a natural model: the same
        q(u) in natural parameters, theta_1 = S^-1 m, theta_2 = -S^-1 / 2."""
        mean_key, chol_key = (prefix + _Q_PREFIX + k for k in _CHOL_KEYS)
        if self.config["variational"] != "natural" or chol_key not in state_dict:
            return
        m, chol = state_dict.pop(mean_key), state_dict.pop(chol_key).tril()
        precision = torch.cholesky_inverse(chol)
        state_dict[prefix + _Q_PREFIX + "natural_vec"] = (precision @ m.unsqueeze(-1)).squeeze(-1)
        state_dict[prefix + _Q_PREFIX + "natural_mat"] = -0.5 * precision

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
        ip = self.gp.whitened.inducing_points
        with torch.no_grad():
            ip.copy_(z.unsqueeze(0).expand_as(ip))
        self._seen, self._steps = [], 0

    def loss(self, frames: torch.Tensor, H: torch.Tensor) -> dict[str, torch.Tensor]:
        if self.num_data.item() <= 0:
            raise ValueError("GPResidual.prepare(frames, H, num_train) must be called before loss(): "
                             "the ELBO needs num_train")
        if self.config["variational"] == "optimal" and self.training:
            self._optimal_step(frames[:, -1].detach(), H[:, 0].detach())
        if self.config["train_path"] == "diagonal":
            return self._diagonal_elbo(frames[:, -1], H[:, 0])
        mll = gpytorch.mlls.VariationalELBO(self.likelihood, self.gp, num_data=int(self.num_data.item()))
        out = self.gp(frames[:, -1])
        loss = -mll(out, H[:, 0])
        return {"loss": loss, "mse": torch.mean((out.mean.detach() - H[:, 0]) ** 2)}

    def _optimal_step(self, x: torch.Tensor, y: torch.Tensor) -> None:
        """variational=optimal: keep the last refresh_batches training batches; after the 1st, 2nd, 4th, ... batch
        (fewer than refresh_every) and then after every refresh_every-th, set q(u) to the ELBO's optimum for the
        current hyperparameters given those batches (gp_math.optimal_q, each window counted num_data / windows)."""
        _refuse_ddp("optimal")
        every, keep = self.config["refresh_every"], self.config["refresh_batches"]
        self._seen = [*self._seen[len(self._seen) + 1 - keep:], (x, y)]
        self._steps += 1
        n = self._steps
        if n % every and (n >= every or n & (n - 1)):
            return
        xs, ys = torch.cat([b[0] for b in self._seen]), torch.cat([b[1] for b in self._seen])
        chunk = 4096
        with torch.no_grad():
            k_zz = self._kernel_terms(xs[:1])[0]
            pairs = ((self._kernel_terms(xs[i:i + chunk])[1], ys[i:i + chunk]) for i in range(0, len(xs), chunk))
            m, chol_s = optimal_q(k_zz, pairs, self.gp.mean_module.constant, self.likelihood.task_noises,
                                  self.gp.whitened.jitter_val, float(self.num_data) / len(xs))
            self._q_factors()  # gpytorch's first-use initialization, so that it does not overwrite this q(u)
            q = self.gp.whitened._variational_distribution
            q.variational_mean.copy_(m)
            q.chol_variational_covar.copy_(chol_s)

    def _q_factors(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(m (T, M), C (T, M, M)) of q(v) = N(m, C C^T), initialized on first use as gpytorch's strategy does."""
        s = self.gp.whitened
        s._clear_cache()  # q(u) is memoized per call; gpytorch's strategy refreshes it in training
        if not s.variational_params_initialized.item():
            s._variational_distribution.initialize_variational_distribution(s.prior_distribution)
            s.variational_params_initialized.fill_(1)
        q = s._variational_distribution
        if self.config["variational"] == "natural":
            dist = s.variational_distribution
            return dist.mean, dist.lazy_covariance_matrix.root.to_dense()
        return q.variational_mean, q.chol_variational_covar.tril()

    def _kernel_terms(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        covar = self.gp.covar_module
        return kernels(self.gp.whitened.inducing_points, x, covar.base_kernel.lengthscale, covar.outputscale,
                       self.config["kernel"])

    def _diagonal_elbo(self, x: torch.Tensor, y: torch.Tensor) -> dict[str, torch.Tensor]:
        """gpytorch's VariationalELBO from the batch's predictive variances only (gp_math.diagonal_elbo), never
        the B x B covariance that gpytorch's multitask strategy builds."""
        m, chol_s = self._q_factors()
        k_zz, k_zx = self._kernel_terms(x)
        loss, mean = diagonal_elbo(k_zz, k_zx, y, m, chol_s, self.gp.covar_module.outputscale,
                                   self.gp.mean_module.constant, self.likelihood.task_noises,
                                   self.gp.whitened.jitter_val, float(self.num_data))
        return {"loss": loss, "mse": torch.mean((mean.detach().mT - y) ** 2)}

    # -- inference --------------------------------------------------------------------------
    def _predictive(self, frames: torch.Tensor):
        """Marginal predictive mean and variance (incl. observation noise) of H_t: (B, 8) each."""
        pred = self.likelihood(self.gp(frames[:, -1]))
        return pred.mean, pred.variance

    def _mean_terms(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(Z / lengthscale (T, M, D), 1 / lengthscale (T, 1, D), outputscale * alpha (T, M, 1), c (T, 1, 1)) of
        the predictive mean c + k(x, Z) alpha, rebuilt when any parameter or buffer changed since the last build."""
        key = tuple((id(t), t._version) for t in (*self.parameters(), *self.buffers()))
        if self._mean_cache is None or self._mean_cache[0] != key:
            with torch.no_grad():
                s, covar = self.gp.whitened, self.gp.covar_module
                z = s.inducing_points
                eye = torch.eye(z.shape[-2], dtype=z.dtype, device=z.device)
                chol = psd_safe_cholesky(covar(z).to_dense() + s.jitter_val * eye)
                alpha = torch.linalg.solve_triangular(chol.mT, s.variational_distribution.mean.unsqueeze(-1),
                                                      upper=True)
                inv_ls = 1.0 / covar.base_kernel.lengthscale
                # detached: plain constants of the fixed model (gpytorch's constant keeps its grad even here),
                # which a traced export (runtime/export.py) may hold
                terms = tuple(t.detach() for t in (z * inv_ls, inv_ls, covar.outputscale.view(-1, 1, 1) * alpha,
                                                   self.gp.mean_module.constant.view(-1, 1, 1)))
            self._mean_cache = (key, terms)
        return self._mean_cache[1]

    def _mean(self, frames: torch.Tensor) -> torch.Tensor:
        """Predictive mean of H_t (B, h_dim): gpytorch's in training mode, the cached form in eval mode (the kernel
        written out: the base kernel of the distance in lengthscale units, as gpytorch's RBF and Matern compute it)."""
        if self.training:
            return self._predictive(frames)[0]
        z_scaled, inv_ls, scaled_alpha, c = self._mean_terms()
        d = torch.cdist(frames[:, -1].unsqueeze(0) * inv_ls, z_scaled)  # (T, B, M)
        k = base_kernel(d, self.config["kernel"])
        return (c + k @ scaled_alpha).squeeze(-1).transpose(0, 1)  # (T, B) -> (B, T); ONNX has no mT

    def _repeat(self, x: torch.Tensor) -> torch.Tensor:
        return x.unsqueeze(-2).expand(*x.shape[:-1], self.spec.horizon, x.shape[-1])

    def predict(self, frames: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        return self._repeat(self._mean(frames))

    def predictive_std(self, frames: torch.Tensor) -> torch.Tensor:
        return self._repeat(self._predictive(frames)[1].clamp_min(0).sqrt())

    def sample(self, frames: torch.Tensor, n: int, generator: torch.Generator | None = None) -> torch.Tensor:
        # Independent windows are scored independently, so per-window marginals suffice; one draw of
        # H_t is held across the horizon, consistent with predict().
        mean, var = self._predictive(frames)
        eps = torch.randn((n, *mean.shape), generator=generator, device=mean.device, dtype=mean.dtype)
        return self._repeat(mean + var.clamp_min(0).sqrt() * eps)
