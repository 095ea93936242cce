"""LinearResidual's settings (models/linear.py): the schema of conf/model/linear.yaml's ``config`` and the only home
of its defaults (plain Python: the config schemas read it before torch is imported)."""

from __future__ import annotations

from dataclasses import dataclass

from aermani.models.residual_form import check_residual

INPUTS = ("frame", "window")


@dataclass
class LinearConfig:
    inputs: str = "frame"  # frame: (zeta_t, tau_{t-1}) only | window: all L+1 frames flattened
    alpha: float = 1e-4  # ridge penalty per window on the normalized weights (0: plain least squares)
    # plain: H_hat from the window | affine: a(window) + C tau_t, C a fitted constant (models/residual_form.py)
    residual: str = "plain"
    # The fit's streaming rule: the module's prepare_windows training windows arrive in blocks of this many, and the
    # centred normal equations are summed over the blocks (two passes: the means, then the cross-products), exact
    # up to float rounding; at most one block (the paper's ~72k windows) is the one-shot fit itself.
    fit_block: int = 131072

    def __post_init__(self):
        if self.inputs not in INPUTS:
            raise ValueError(f"inputs={self.inputs!r} not allowed; choose one of {INPUTS}")
        if not float(self.alpha) >= 0:
            raise ValueError(f"alpha must be >= 0, got {self.alpha}")
        self.alpha = float(self.alpha)
        if not int(self.fit_block) >= 1:
            raise ValueError(f"fit_block must be a whole number of windows >= 1, got {self.fit_block}")
        self.fit_block = int(self.fit_block)
        check_residual(self.residual, "linear")
