"""The rates of one closed-loop trial as a plan: which loops run at physics step k.

Physics at ``physics_hz``; predictor frames at ``data_hz`` (the models' training rate); the full controller at
``control_hz``; between control steps the arm rows at ``joint_hz`` and the attitude rows at ``attitude_hz`` (a rate
equal to control_hz means no inner loop). Every rate divides the one above it, so each tick is a step count.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from aermani.conventions import check_rate_divides


class Ticks(NamedTuple):
    data: bool  # push a predictor frame
    control: bool  # full controller step (adapts sigma_hat, new H_hat)
    joint: bool  # arm rows only, between control steps
    attitude: bool  # attitude rows only, between control steps

    @property
    def measure(self) -> bool:
        """Some loop reads the sensors at this step."""
        return self.data or self.joint or self.attitude

    @property
    def command(self) -> bool:
        """Some loop sets a new command at this step."""
        return self.control or self.joint or self.attitude


class TimingPlan:
    def __init__(self, physics_hz: float, data_hz: float, control_hz: float, joint_hz: float, attitude_hz: float,
                 duration_s: float):
        self.physics_hz = float(physics_hz)
        self.n_data = check_rate_divides(physics_hz, data_hz, "physics_hz", "data_hz")
        self.n_ctrl = self.n_data * check_rate_divides(data_hz, control_hz, "data_hz", "control_hz")
        self.n_joint = check_rate_divides(physics_hz, joint_hz, "physics_hz", "joint_hz")
        self.n_att = check_rate_divides(physics_hz, attitude_hz, "physics_hz", "attitude_hz")
        check_rate_divides(joint_hz, control_hz, "joint_hz", "control_hz")
        check_rate_divides(attitude_hz, control_hz, "attitude_hz", "control_hz")
        self.joint_loop = joint_hz > control_hz
        self.attitude_loop = attitude_hz > control_hz
        self.n_steps = int(math.ceil(float(duration_s) * self.physics_hz))

    @classmethod
    def from_config(cls, cfg, duration_s: float) -> "TimingPlan":
        return cls(cfg.physics_hz, cfg.data_hz, cfg.control_hz, cfg.joint_hz, cfg.attitude_hz, duration_s)

    def time(self, k: int) -> float:
        return k / self.physics_hz

    def ticks(self, k: int) -> Ticks:
        control = k % self.n_ctrl == 0
        return Ticks(data=k % self.n_data == 0, control=control,
                     joint=self.joint_loop and not control and k % self.n_joint == 0,
                     attitude=self.attitude_loop and not control and k % self.n_att == 0)
