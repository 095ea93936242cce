"""The failure checks of a closed-loop trial, on the true state: a failure ends that trial and is counted.

"nan" (non-finite state or command), "flip" (|roll| or |pitch| > max_tilt_deg), "ground_impact" (base within
min_height of its rest height during the airborne phases, or descending faster than hard_hit_speed near the
ground), "off_path" (farther than off_path_m from the reference path), "timeout" (wall clock), "exception"
(a crashing physics step: recorded with its message by the trial).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aermani.control.mission import FLIGHT_PHASES

FAILURES = ("nan", "flip", "ground_impact", "off_path", "timeout", "exception")


@dataclass
class FailureConfig:
    max_tilt_deg: float = 90.0
    min_height: float = 0.05  # above the rest height, during airborne phases
    hard_hit_speed: float = 2.0  # [m/s] downward, within 0.1 m of the rest height
    off_path_m: float = 2.0
    max_wall_s: float = 600.0


class FailureCheck:
    """``check(chi, chi_dot, t, wall_s) -> reason or None`` against one mission flown from ``rest_z``."""

    def __init__(self, cfg: FailureConfig, mission, rest_z: float):
        self.cfg, self.mission, self.rest_z = cfg, mission, float(rest_z)
        self.max_tilt = np.deg2rad(cfg.max_tilt_deg)

    def check(self, chi, chi_dot, t: float, wall_s: float = 0.0) -> str | None:
        fc = self.cfg
        if not (np.all(np.isfinite(chi)) and np.all(np.isfinite(chi_dot))):
            return "nan"
        if abs(chi[3]) > self.max_tilt or abs(chi[4]) > self.max_tilt:
            return "flip"
        height = chi[2] - self.rest_z
        airborne = self.mission.phase(t) in FLIGHT_PHASES
        if (airborne and height < fc.min_height) or (height < 0.1 and chi_dot[2] < -fc.hard_hit_speed):
            return "ground_impact"
        if self.mission.path_distance(chi[:3]) > fc.off_path_m:
            return "off_path"
        if wall_s > fc.max_wall_s:
            return "timeout"
        return None
