"""SysIDResidual's settings (models/sysid.py): the schema of conf/model/sysid.yaml's ``config`` and the only home of
its defaults (plain Python: the config schemas read it before torch is imported)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class SysIDConfig:
    degree: int = 2  # polynomial library degree: 1, 2 or 3
    threshold: float = 0.02  # STLSQ threshold
    alpha: float = 1e-3  # ridge
    max_iter: int = 20
    trig: bool = True  # sin/cos of the angles in the library

    def __post_init__(self):
        if int(self.degree) not in (1, 2, 3):
            raise ValueError(f"degree must be 1, 2 or 3, got {self.degree}")
        if self.threshold < 0 or self.alpha < 0 or int(self.max_iter) < 1:
            raise ValueError(f"need threshold>=0, alpha>=0, max_iter>=1; got threshold={self.threshold}, "
                             f"alpha={self.alpha}, max_iter={self.max_iter}")
        self.degree, self.max_iter, self.trig = int(self.degree), int(self.max_iter), bool(self.trig)
        self.threshold, self.alpha = float(self.threshold), float(self.alpha)
