"""PID cascade used for data collection (docs/design.md §4, §5): its output is the generalized command tau (8 entries,
docs/design.md §2).

position PID -> world force F = m_nom (acc_d + Kp e + Kd e_dot + Ki int e) + m_nom g e3 (tilt and vertical clamp)
  -> desired roll/pitch from F's direction and the desired yaw (attitude.desired_roll_pitch, Z-Y-X)
  -> attitude PID on Euler angles giving the Euler-row torques tau_eta (body moment = W^-T tau_eta in the sim)
  -> joint PID + optional gravity compensation of the nominal arm (kinematics.arm_gravity_torques).
The roll/pitch entries of chi_d are ignored (the attitude follows from the force); yaw, joints follow chi_d.
"""

from __future__ import annotations

import math

import numpy as np

from ..conventions import GRAVITY
from ..sim.kinematics import arm_gravity_torques
from .attitude import desired_roll_pitch


def _floats(v) -> list:
    return v.tolist() if isinstance(v, np.ndarray) else [float(u) for u in v]


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class PIDCascade:
    def __init__(
        self,
        mass: float = 3.0,
        kp_pos=(4.0, 4.0, 8.0),
        kd_pos=(3.5, 3.5, 5.0),
        ki_pos=(1.0, 1.0, 3.0),
        kp_att=(9.0, 9.0, 3.0),
        kd_att=(1.2, 1.2, 0.8),
        ki_att=(4.0, 4.0, 1.0),
        kp_joint=(4.0, 3.0),
        kd_joint=(0.4, 0.25),
        ki_joint=(2.0, 2.0),
        gravity_comp: bool = True,
        link_lengths=(0.18, 0.18),
        link_masses=(0.25, 0.2),
        tip_mass: float = 0.1,
        tip_dist: float = 0.205,
        max_tilt_deg: float = 35.0,
        int_limit_pos: float = 3.0,  # [m/s^2] integral share of the commanded acceleration
        int_limit_att: float = 1.5,  # [N m]
        int_limit_joint: float = 1.5,  # [N m]
        gravity: float = GRAVITY,
    ):
        if not mass > 0:
            raise ValueError(f"mass must be positive, got {mass!r}")
        if not 0 < max_tilt_deg < 90:
            raise ValueError(f"max_tilt_deg must be in (0, 90), got {max_tilt_deg!r}")
        self.mass, self.g = float(mass), float(gravity)
        arr = lambda x, n, name: self._gains(x, n, name)  # noqa: E731
        self.kp_pos, self.kd_pos = arr(kp_pos, 3, "kp_pos"), arr(kd_pos, 3, "kd_pos")
        self.ki_pos = arr(ki_pos, 3, "ki_pos")
        self.kp_att, self.kd_att = arr(kp_att, 3, "kp_att"), arr(kd_att, 3, "kd_att")
        self.ki_att = arr(ki_att, 3, "ki_att")
        self.kp_j, self.kd_j = arr(kp_joint, 2, "kp_joint"), arr(kd_joint, 2, "kd_joint")
        self.ki_j = arr(ki_joint, 2, "ki_joint")
        self.gravity_comp = bool(gravity_comp)
        self.arm = (float(link_lengths[0]), float(link_lengths[1]), float(link_masses[0]), float(link_masses[1]),
                    float(tip_mass), float(tip_dist))
        self.tan_tilt = math.tan(math.radians(max_tilt_deg))
        self.lim = (float(int_limit_pos), float(int_limit_att), float(int_limit_joint))
        self.reset()

    @staticmethod
    def _gains(x, n, name):
        a = np.asarray(x, dtype=float).reshape(-1)
        if a.size == 1:
            a = np.repeat(a, n)
        if a.shape != (n,) or np.any(a < 0) or not np.all(np.isfinite(a)):
            raise ValueError(f"{name} must be {n} non-negative gains, got {x!r}")
        return tuple(a.tolist())

    def reset(self) -> None:
        # integrators hold output units (Ki * integral of e), clipped to the limits (anti-windup)
        self.i_pos = [0.0, 0.0, 0.0]
        self.i_att = [0.0, 0.0, 0.0]
        self.i_joint = [0.0, 0.0]
        self.last_attitude_d = (0.0, 0.0, 0.0)

    def command(self, chi, chi_dot, chi_d, chi_dot_d, chi_ddot_d, dt: float) -> np.ndarray:
        """tau (8) for the measured state and the reference (plain floats: on 3-vectors numpy's per-call cost
        outweighs the arithmetic)."""
        if not dt > 0:
            raise ValueError(f"dt must be positive, got {dt!r}")
        x, xd, r, rd, rdd = _floats(chi), _floats(chi_dot), _floats(chi_d), _floats(chi_dot_d), _floats(chi_ddot_d)
        if not (len(x) == len(xd) == len(r) == len(rd) == len(rdd) == 8):
            raise ValueError("chi, chi_dot, chi_d, chi_dot_d, chi_ddot_d must each have 8 entries")
        lp, la, lj = self.lim
        m, g = self.mass, self.g
        kp, kd, ki = self.kp_pos, self.kd_pos, self.ki_pos
        F = [0.0, 0.0, 0.0]
        for i in range(3):
            e = r[i] - x[i]
            self.i_pos[i] = min(lp, max(-lp, self.i_pos[i] + ki[i] * e * dt))
            F[i] = m * (rdd[i] + kp[i] * e + kd[i] * (rd[i] - xd[i]) + self.i_pos[i])
        F[2] = max(F[2] + m * g, 0.2 * m * g)
        h = math.hypot(F[0], F[1])
        hmax = F[2] * self.tan_tilt
        if h > hmax:
            F[0] *= hmax / h
            F[1] *= hmax / h
        yaw_d = r[5]
        roll_d, pitch_d = desired_roll_pitch(F, yaw_d)
        self.last_attitude_d = (roll_d, pitch_d, yaw_d)
        ea = (roll_d - x[3], pitch_d - x[4], _wrap(yaw_d - x[5]))
        ead = (-xd[3], -xd[4], rd[5] - xd[5])
        kp, kd, ki = self.kp_att, self.kd_att, self.ki_att
        tau = F
        for i in range(3):
            self.i_att[i] = min(la, max(-la, self.i_att[i] + ki[i] * ea[i] * dt))
            tau.append(kp[i] * ea[i] + kd[i] * ead[i] + self.i_att[i])
        kp, kd, ki = self.kp_j, self.kd_j, self.ki_j
        if self.gravity_comp:
            # gravity in body axes = R^T (0, 0, -g): minus g times the third row of R (Z-Y-X)
            sr, cr, sp, cp = math.sin(x[3]), math.cos(x[3]), math.sin(x[4]), math.cos(x[4])
            g_body = (g * sp, -g * cp * sr, -g * cp * cr)
            l1, l2, m1, m2, mt, td = self.arm
            gc = arm_gravity_torques(x[6], x[7], g_body, l1, l2, m1, m2, mt, td)
        else:
            gc = (0.0, 0.0)
        for i in range(2):
            e = r[6 + i] - x[6 + i]
            self.i_joint[i] = min(lj, max(-lj, self.i_joint[i] + ki[i] * e * dt))
            tau.append(kp[i] * e + kd[i] * (rd[6 + i] - xd[6 + i]) + self.i_joint[i] - gc[i])
        return np.array(tau)
