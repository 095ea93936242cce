"""What differs between the trials of a closed-loop cell: each trial seed draws its own conditions.

Per seed (independent streams, so turning one draw off leaves the others' numbers unchanged):
  initial offset : start x, y ~ N(0, initial_offset_xy_m^2) each, yaw ~ N(0, initial_offset_yaw_deg^2)
  wind mean      : horizontal, direction ~ U(0, 360 deg), speed ~ U(0, wind_mean_max_ms) (vertical 0), added
                   to the sim's aero.wind_mean
  gust intensity : the Ornstein-Uhlenbeck gust std ~ U(gust_std_ms[0], gust_std_ms[1]) per axis (the sim's time
                   constant); the gust path itself is the simulator's seeded draw
  sensor noise   : the simulator's seeded draw (its std from conf/sim)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TrialConditions:
    offset_xy: np.ndarray  # [m]
    offset_yaw: float  # [rad]
    wind_mean: np.ndarray  # (3,) [m/s]
    gust_std: float  # [m/s]

    @classmethod
    def draw(cls, seed: int, offset_xy_m: float, offset_yaw_deg: float, wind_mean_max_ms: float,
             gust_std_ms) -> "TrialConditions":
        rng = np.random.default_rng([int(seed), 7919])
        offset_xy = rng.normal(0.0, offset_xy_m, 2)
        offset_yaw = float(np.deg2rad(rng.normal(0.0, offset_yaw_deg)))
        wrng = np.random.default_rng([int(seed), 104729])
        heading, speed = wrng.uniform(0.0, 2 * np.pi), wrng.uniform(0.0, wind_mean_max_ms)
        gust = float(wrng.uniform(*gust_std_ms))
        return cls(offset_xy, offset_yaw, np.array([speed * np.cos(heading), speed * np.sin(heading), 0.0]), gust)

    def apply_to_sim(self, sim: dict) -> dict:
        """A copy of the sim config dict with this trial's wind (used only where effects.wind is on): the drawn mean
        adds to sim.aero.wind_mean (zero in conf/sim), the drawn gust std replaces sim.aero.gust_std."""
        aero = dict(sim.get("aero") or {})
        base = np.asarray(aero.get("wind_mean", (0.0, 0.0, 0.0)), float)
        aero.update(wind_mean=(base + self.wind_mean).tolist(), gust_std=self.gust_std)
        return {**sim, "aero": aero}

    def start_state(self, chi0) -> np.ndarray:
        chi = np.array(chi0, float)
        chi[:2] += self.offset_xy
        chi[5] += self.offset_yaw
        return chi
