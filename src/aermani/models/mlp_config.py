"""MLPResidual's settings (models/mlp.py): the schema of conf/model/mlp.yaml's ``config`` and the only home of its
defaults (plain Python: the config schemas read it before torch is imported)."""

from __future__ import annotations

from dataclasses import dataclass, field

from aermani.models.residual_form import check_residual


@dataclass
class MLPConfig:
    hidden: list = field(default_factory=lambda: [256, 256, 256])  # hidden layer widths
    spectral_norm: bool = True
    lipschitz: float = 16.0  # bound on the network's Lipschitz constant (normalized units; models/mlp.py says why 16)
    n_power_iterations: int = 1  # spectral-norm power-iteration steps per training forward
    refresh_iters: int = 100  # more power iterations on the switch to eval, so the deployed bound is tight
    # plain: H_hat from the frame | affine: a(frame) + B(frame) tau_t, B full (6+n)x(6+n) (models/residual_form.py)
    residual: str = "plain"

    def __post_init__(self):
        self.hidden = [int(h) for h in self.hidden]
        if not self.hidden or min(self.hidden) < 1:
            raise ValueError(f"hidden must be a non-empty list of positive widths, got {self.hidden}")
        if not self.lipschitz > 0:
            raise ValueError(f"lipschitz must be > 0, got {self.lipschitz}")
        if int(self.n_power_iterations) < 1 or int(self.refresh_iters) < 0:
            raise ValueError(f"need n_power_iterations >= 1 and refresh_iters >= 0, got "
                             f"{self.n_power_iterations} and {self.refresh_iters}")
        self.spectral_norm, self.lipschitz = bool(self.spectral_norm), float(self.lipschitz)
        self.n_power_iterations, self.refresh_iters = int(self.n_power_iterations), int(self.refresh_iters)
        check_residual(self.residual, "mlp")
