"""Unmodelled aerodynamic effects, plain-float math (called every physics step).

- body drag, linear + quadratic in airspeed, body axes;
- ground effect: Cheeseman-Bennett thrust gain 1 / (1 - (R / 4h)^2) per rotor, h clamped at min_ratio * R;
- rotor downwash on the arm: each link collects a downward force proportional to rotor thrust, to the length of link
  seen from above (|sin| of its angle to the vertical) and to a Gaussian footprint of each rotor wake;
- wind: constant mean plus an Ornstein-Uhlenbeck gust per world axis (seeded).
"""

from __future__ import annotations

import math

import numpy as np


def body_drag(vb, lin, quad):
    """Drag force in body axes for body-axes airspeed vb."""
    speed = math.sqrt(vb[0] * vb[0] + vb[1] * vb[1] + vb[2] * vb[2])
    return (
        -(lin[0] + quad[0] * speed) * vb[0],
        -(lin[1] + quad[1] * speed) * vb[1],
        -(lin[2] + quad[2] * speed) * vb[2],
    )


def ground_effect_gain(ratio: float, min_ratio: float) -> float:
    """Thrust gain of a rotor at height ratio h / R above the ground, the ratio clamped at min_ratio."""
    if ratio < min_ratio:
        ratio = min_ratio
    return 1.0 / (1.0 - 0.0625 / (ratio * ratio))


class Downwash:
    """Downwash force on the arm links; returns the equivalent generalized forces."""

    def __init__(self, rotor_xy, rotor_radius: float, coeff: float, width: float):
        d = abs(float(rotor_xy[0][0]))
        if any(abs(abs(x) - d) > 1e-12 or abs(abs(y) - d) > 1e-12 for x, y in rotor_xy):
            raise ValueError(f"Downwash expects an X layout with rotors at (+-d, +-d), got {rotor_xy}")
        self.d = d
        self.inv2s2 = 1.0 / (2.0 * (width * rotor_radius) ** 2)
        self.cy = math.exp(-d * d * self.inv2s2)  # lateral offset of every rotor from the arm plane y = 0
        self.coeff = coeff

    def geometry(self, alpha1, alpha2, l1, l2):
        """Downwash per N of front-pair (rotors 0, 3) and back-pair (1, 2) thrust:
        (fz, my, t1, t2) for the front pair followed by the same for the back pair (8 floats).

        Force on a link = coeff * (horizontal length l |sin a|) * sum_r T_r * footprint_r at the link midpoint
        (midpoint rule; the footprint width ~ one link length). A downward force Fd at body point (px, 0, pz) adds
        Fz = -Fd, base moment My = px*Fd about the COM and torque (px - ox)*Fd about each joint at (ox, oz) that
        carries it (virtual work, exact for the multibody). Rotors sit at (+-d, +-d), so the Gaussian footprint
        factorizes: exp(-d^2 k) * exp(-(px -+ d)^2 k)."""
        k, d, exp = self.inv2s2, self.d, math.exp
        h1 = -l1 * math.sin(alpha1)  # joint 2 x; joint 1 is at x = 0
        h2 = -l2 * math.sin(alpha1 + alpha2)  # horizontal extent of link 2
        c1 = self.coeff * self.cy * abs(h1)
        c2 = self.coeff * self.cy * abs(h2)
        p1 = 0.5 * h1
        p2 = h1 + 0.5 * h2
        out = []
        for s in (d, -d):
            fd1 = c1 * exp(-(p1 - s) ** 2 * k)
            fd2 = c2 * exp(-(p2 - s) ** 2 * k)
            t1 = p1 * fd1 + p2 * fd2
            out += [-(fd1 + fd2), t1, t1, 0.5 * h2 * fd2]
        return tuple(out)

    def wrench(self, thrusts, alpha1, alpha2, l1, l2):
        """(Fz_body, My_body, tau_joint1, tau_joint2) of the downwash for rotor thrusts (4,) and joint angles."""
        g = self.geometry(alpha1, alpha2, l1, l2)
        tf, tb = thrusts[0] + thrusts[3], thrusts[1] + thrusts[2]
        return tuple(tf * g[i] + tb * g[i + 4] for i in range(4))


class Gusts:
    """Exact discrete OU process per world axis; normals drawn in blocks to keep the step cheap."""

    def __init__(self, rng: np.random.Generator, std: float, time_constant: float, dt: float, block: int = 4096):
        self.rng, self.std, self.block = rng, std, block
        self.a = math.exp(-dt / time_constant)
        self.b = std * math.sqrt(1.0 - self.a * self.a)
        self.reset()

    def reset(self) -> None:
        # start in the stationary distribution; updated in place (callers may hold a reference to self.g)
        g = [float(x) for x in self.std * self.rng.standard_normal(3)]
        if hasattr(self, "g"):
            self.g[:] = g
        else:
            self.g = g
        self._buf = self.rng.standard_normal((self.block, 3)).tolist()
        self._i = 0

    def step(self):
        if self._i == self.block:
            self._buf = self.rng.standard_normal((self.block, 3)).tolist()
            self._i = 0
        n = self._buf[self._i]
        self._i += 1
        a, b, g = self.a, self.b, self.g
        g[0] = a * g[0] + b * n[0]
        g[1] = a * g[1] + b * n[1]
        g[2] = a * g[2] + b * n[2]
        return g
