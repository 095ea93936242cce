"""The whitened SVGP's terms as plain tensor functions (models/gp.py), batched over the T independent outputs:
the kernel, the ELBO from the predictive variances only, and the optimal q(u) for fixed hyperparameters.

Shapes: inducing inputs z (T, M, D), inputs x (B, D), targets y (B, T); per output the lengthscales (T, 1, D), the
outputscale, mean constant and noise variance (T,). Whitening: u = L v with K_ZZ + jitter I = L L^T, q(v) = N(m, S),
S = C C^T, A = L^-1 K_ZX; f(x) | q ~ N(c + A^T m, k(x, x) - diag(A^T A) + diag(A^T S A)).
"""

from __future__ import annotations

import math

import torch
from linear_operator.utils.cholesky import psd_safe_cholesky

_NU = {"matern12": 0.5, "matern32": 1.5, "matern52": 2.5}


def base_kernel(d: torch.Tensor, kernel: str) -> torch.Tensor:
    """The base kernel (before the outputscale) of the distance d in lengthscale units, as gpytorch's RBF and Matern
    kernels compute it."""
    if kernel == "rbf":
        return torch.exp(-0.5 * d * d)
    nu = _NU[kernel]
    r = math.sqrt(2 * nu) * d
    return torch.exp(-r) * (1 if nu == 0.5 else (1 + r if nu == 1.5 else 1 + r + r * r / 3))


def kernels(z: torch.Tensor, x: torch.Tensor, lengthscale: torch.Tensor, outputscale: torch.Tensor,
            kernel: str) -> tuple[torch.Tensor, torch.Tensor]:
    """(K_ZZ (T, M, M), K_ZX (T, M, B)), all outputs in one batched call each. Inputs are centred on the inducing
    points' mean first (distances do not change; their rounding stays small, as gpytorch centres)."""
    inv_ls, scale = 1.0 / lengthscale, outputscale.view(-1, 1, 1)
    zs = z * inv_ls
    centre = zs.mean(-2, keepdim=True).detach()
    zs = zs - centre
    k_zz = scale * base_kernel(torch.cdist(zs, zs), kernel)
    k_zx = scale * base_kernel(torch.cdist(zs, x * inv_ls - centre), kernel)
    return k_zz, k_zx


def whitening_factor(k_zz: torch.Tensor, jitter: float) -> torch.Tensor:
    """L with L L^T = K_ZZ + jitter I, factored in float64 as gpytorch does (float64 out)."""
    eye = torch.eye(k_zz.shape[-1], dtype=torch.float64, device=k_zz.device)
    return psd_safe_cholesky(k_zz.double() + jitter * eye)


def diagonal_elbo(k_zz: torch.Tensor, k_zx: torch.Tensor, y: torch.Tensor, m: torch.Tensor, chol_s: torch.Tensor,
                  outputscale: torch.Tensor, constant: torch.Tensor, noise: torch.Tensor, jitter: float,
                  num_data: float) -> tuple[torch.Tensor, torch.Tensor]:
    """(the negative minibatch ELBO per window, gpytorch's VariationalELBO; the predictive means (T, B)). The
    triangular solve runs in the inputs' dtype with the float64 factor cast down, as gpytorch's variance-only
    training path does."""
    chol = whitening_factor(k_zz, jitter).to(k_zx.dtype)
    a = torch.linalg.solve_triangular(chol, k_zx, upper=False)
    mean = constant.unsqueeze(-1) + (a.mT @ m.unsqueeze(-1)).squeeze(-1)
    # k(x, x) of a stationary kernel is its outputscale; gpytorch adds the jitter to the data block too
    var = outputscale.unsqueeze(-1) + jitter + (chol_s.mT @ a).square().sum(-2) - a.square().sum(-2)
    noise = noise.unsqueeze(-1)
    log_lik = -0.5 * (((y.mT - mean).square() + var) / noise + noise.log() + math.log(2 * math.pi)).sum()
    diag = chol_s.diagonal(dim1=-2, dim2=-1)
    kl = 0.5 * (chol_s.square().sum() + m.square().sum() - m.numel() - 2 * diag.abs().log().sum())
    return kl / num_data - log_lik / y.shape[0], mean


@torch.no_grad()
def optimal_q(k_zz: torch.Tensor, k_zx_chunks, constant: torch.Tensor, noise: torch.Tensor, jitter: float,
              weight: float) -> tuple[torch.Tensor, torch.Tensor]:
    """(m (T, M), C (T, M, M)) of the q(v) that maximises the ELBO for fixed hyperparameters, from the streamed sums
    A A^T and A (y - c), A = L^-1 K_ZX, over (K_ZX chunk (T, M, n), y chunk (n, T)) pairs, each window counted
    `weight` times (num_data / windows seen: the ELBO's likelihood term estimated from them). Gaussian likelihood, so
    in closed form: P = I + weight A A^T / noise, S = P^-1, m = S A (y - c) weight / noise (the Titsias / SGPR
    optimum). A is solved per chunk in the kernel's dtype, as the ELBO solves it, so that A A^T is a Gram matrix
    (P >= I in floating point too); the sums and the rest in float64."""
    chol = whitening_factor(k_zz, jitter)
    kk = rhs = 0.0
    for k_zx, y in k_zx_chunks:
        a = torch.linalg.solve_triangular(chol.to(k_zx.dtype), k_zx, upper=False)
        r = (y.mT - constant.unsqueeze(-1)).unsqueeze(-1)
        kk, rhs = kk + (a @ a.mT).double(), rhs + (a @ r).double()
    w = weight / noise.double().view(-1, 1, 1)
    precision = torch.eye(kk.shape[-1], dtype=torch.float64, device=kk.device) + w * kk
    chol_p = psd_safe_cholesky(0.5 * (precision + precision.mT))
    m = torch.cholesky_solve(w * rhs, chol_p).squeeze(-1)
    chol_s = psd_safe_cholesky(torch.cholesky_inverse(chol_p))
    return m, chol_s
