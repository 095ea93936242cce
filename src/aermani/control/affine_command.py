"""The command of a control-affine residual in closed form.

With H_hat_t = a + B tau_t and a law tau_t = v + H_hat_t (v: the rest of the law), the command is the solution of
(I - B) tau_t = v + a, one (6+n)x(6+n) solve per control step. Where I - B is ill-conditioned (2-norm condition
number above ``cond_max``, or not finite) the solve is refused and the caller falls back to the plain H_hat at the
previous command, a + B tau_(t-1); each refusal is counted in the flight record.
"""

from __future__ import annotations

import numpy as np


def solve_command(v, a, B, cond_max: float) -> np.ndarray | None:
    """tau with (I - B) tau = v + a, or None where cond(I - B) > cond_max (or is not finite)."""
    A = np.eye(len(v)) - np.asarray(B, float)
    if not np.all(np.isfinite(A)) or not np.linalg.cond(A) <= float(cond_max):
        return None
    return np.linalg.solve(A, np.asarray(v, float) + np.asarray(a, float))
