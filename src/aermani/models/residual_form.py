"""Which form of the residual a model learns (model.config.residual), plain Python: the config schemas read it
before torch is imported.

plain : H_hat_t = f(window), the window holding tau_{t-1} at most (the paper's; every model).
affine: H_hat_t = a(window) + B(window) tau_t, the control-affine form of H = tau - Mbar chi_ddot, whose slope in
        tau_t is I - Mbar M^-1. a and B never see tau_t; the logged tau_t is a training target-side
        input, and the controller solves (I - B) tau_t = v + a for it (control/affine_command.py). Linear and MLP only.
"""

from __future__ import annotations

RESIDUALS = ("plain", "affine")


def check_residual(value: str, model: str) -> str:
    if value not in RESIDUALS:
        raise ValueError(f"model.config.residual={value!r} not allowed for {model}; choose one of {RESIDUALS}")
    return value
