"""What differs between the trials of a closed-loop cell: each trial seed draws its own conditions.

Per seed (independent streams, so turning one draw off leaves the others' numbers unchanged):
  initial offset : start x, y ~ N(0, initial_offset_xy_m^2) each, yaw ~ N(0, initial_offset_yaw_deg^2)
  wind           : with eval.wind (TrialWind), a horizontal mean wind and a gust intensity (below)
  sensor noise   : the simulator's seeded draw (its std from conf/sim)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class TrialWind:
    """The closed-loop trials' wind (eval.wind; null: no wind). Each trial seed draws a horizontal mean wind,
    heading ~ U(0, 360) deg and speed ~ U(0, mean_max_ms), added to sim.aero.wind_mean, and a gust std per axis ~
    U(gust_std_ms[0], gust_std_ms[1]) m/s, which the simulator's Ornstein-Uhlenbeck gusts take (its time constant,
    its seeded gust path). This is the trials' only wind switch and gust intensity: the closed loop refuses a sim
    config that sets sim.effects.wind or sim.aero.gust_std, which it would not use."""

    mean_max_ms: float = 1.0
    gust_std_ms: list = field(default_factory=lambda: [0.25, 0.75])

    def __post_init__(self):
        if not float(self.mean_max_ms) >= 0:
            raise ValueError(f"closed_loop.wind.mean_max_ms must be >= 0 m/s, got {self.mean_max_ms}")
        g = list(self.gust_std_ms)
        if len(g) != 2 or not 0 <= float(g[0]) <= float(g[1]):
            raise ValueError(f"closed_loop.wind.gust_std_ms must be [low, high] with 0 <= low <= high, got {g}")


@dataclass(frozen=True)
class TrialConditions:
    offset_xy: np.ndarray  # [m]
    offset_yaw: float  # [rad]
    wind_mean: np.ndarray  # (3,) [m/s], drawn (zero without wind)
    gust_std: float | None  # [m/s] per axis; None without wind

    @classmethod
    def draw(cls, seed: int, offset_xy_m: float, offset_yaw_deg: float, wind: TrialWind | None) -> "TrialConditions":
        rng = np.random.default_rng([int(seed), 7919])
        offset_xy = rng.normal(0.0, offset_xy_m, 2)
        offset_yaw = float(np.deg2rad(rng.normal(0.0, offset_yaw_deg)))
        if wind is None:
            return cls(offset_xy, offset_yaw, np.zeros(3), None)
        wrng = np.random.default_rng([int(seed), 104729])
        heading, speed = wrng.uniform(0.0, 2 * np.pi), wrng.uniform(0.0, float(wind.mean_max_ms))
        gust = float(wrng.uniform(*wind.gust_std_ms))
        return cls(offset_xy, offset_yaw, np.array([speed * np.cos(heading), speed * np.sin(heading), 0.0]), gust)

    def start_state(self, chi0) -> np.ndarray:
        chi = np.array(chi0, float)
        chi[:2] += self.offset_xy
        chi[5] += self.offset_yaw
        return chi
