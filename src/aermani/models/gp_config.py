"""GPResidual's settings (models/gp.py): the schema of conf/model/gp.yaml's ``config`` and the only home of its
defaults (plain Python: the config schemas read it before torch is imported)."""

from __future__ import annotations

from dataclasses import dataclass

KERNELS = ("rbf", "matern12", "matern32", "matern52")
INDUCING_INITS = ("kmeans", "random")
VARIATIONAL = ("cholesky", "natural", "optimal")
TRAIN_PATHS = ("diagonal", "reference")


@dataclass
class GPConfig:
    num_inducing: int = 128  # inducing points per H component
    kernel: str = "matern52"  # one of KERNELS
    # The inducing-point rule: k-means (kmeans_iters Lloyd iterations, seeded by `seed`) on the current frames of
    # the module's prepare_windows training windows drawn at random (seeded by data.seed), the same for every H
    # component, then learned with the kernel while learn_inducing; random: a random subset of those windows.
    inducing_init: str = "kmeans"
    kmeans_iters: int = 15
    learn_inducing: bool = True
    # cholesky: q(u) = N(m, L L^T) moved by the optimizer like any weight; natural: q(u) in natural parameters moved
    # by natural-gradient steps of ngd_lr, the optimizer moves the rest (models/gp.py); optimal: q(u) = N(m, L L^T)
    # set in closed form to the ELBO's optimum for the current hyperparameters given the last refresh_batches
    # training batches, after the 1st, 2nd, 4th, ... batch and then every refresh_every-th; the optimizer moves the
    # rest
    variational: str = "optimal"
    ngd_lr: float = 0.1
    refresh_every: int = 50
    refresh_batches: int = 200
    # How the training loss is computed, the same ELBO either way (an execution key): diagonal, from the batch's
    # predictive variances only; reference, gpytorch's VariationalELBO (accel=off)
    train_path: str = "diagonal"
    noise_init: float = 0.1  # initial noise variance per H component
    seed: int = 0  # the inducing points' initialization

    def __post_init__(self):
        if int(self.num_inducing) < 1:
            raise ValueError(f"num_inducing must be >= 1, got {self.num_inducing}")
        if self.kernel not in KERNELS:
            raise ValueError(f"kernel={self.kernel!r} not allowed; choose one of {KERNELS}")
        if self.inducing_init not in INDUCING_INITS:
            raise ValueError(f"inducing_init={self.inducing_init!r} not allowed; choose 'kmeans' or 'random'")
        if self.variational not in VARIATIONAL:
            raise ValueError(f"variational={self.variational!r} not allowed; choose one of {VARIATIONAL}")
        if self.train_path not in TRAIN_PATHS:
            raise ValueError(f"train_path={self.train_path!r} not allowed; choose one of {TRAIN_PATHS}")
        if int(self.refresh_every) < 1 or int(self.refresh_batches) < 1:
            raise ValueError(f"refresh_every and refresh_batches must be >= 1, got {self.refresh_every}, "
                             f"{self.refresh_batches}")
        if not 0 < float(self.ngd_lr) <= 1:
            raise ValueError(f"ngd_lr must be in (0, 1], got {self.ngd_lr}")
        if not self.noise_init > 0:
            raise ValueError(f"noise_init must be > 0, got {self.noise_init}")
        self.num_inducing, self.kmeans_iters, self.seed = int(self.num_inducing), int(self.kmeans_iters), int(self.seed)
        self.refresh_every, self.refresh_batches = int(self.refresh_every), int(self.refresh_batches)
        self.noise_init, self.ngd_lr = float(self.noise_init), float(self.ngd_lr)
        self.learn_inducing = bool(self.learn_inducing)
