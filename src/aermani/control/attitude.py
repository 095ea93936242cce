"""Desired attitude from a desired world force (Mellinger & Kumar 2011, rewritten for Z-Y-X Euler angles).

Mellinger-Kumar build b3 = F/|F|, b2 = b3 x x_c / |.| with x_c = (cos yaw, sin yaw, 0) and read the angles of their
Z-X-Y parametrization. chi uses Z-Y-X, R = Rz(yaw) Ry(pitch) Rx(roll), whose third column, rotated back by Rz(-yaw), is
    a = Rz(yaw)^T b3 = (cos roll sin pitch, -sin roll, cos roll cos pitch)
so  roll = atan2(-a_y, sqrt(a_x^2 + a_z^2)),  pitch = atan2(a_x, a_z)  — exact for every force with a_z > 0.
"""

from __future__ import annotations

import math

import numpy as np


def rotation_zyx(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll), body -> world (PyBullet's convention)."""
    sr, cr = math.sin(roll), math.cos(roll)
    sp, cp = math.sin(pitch), math.cos(pitch)
    sy, cy = math.sin(yaw), math.cos(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def desired_roll_pitch(force_world, yaw: float) -> tuple[float, float]:
    """Roll and pitch (Z-Y-X) that align body z with force_world at the given yaw."""
    try:
        if len(force_world) != 3:
            raise ValueError
        fx, fy, fz = float(force_world[0]), float(force_world[1]), float(force_world[2])
    except (TypeError, ValueError):
        raise ValueError(f"force_world must be a 3-vector, got {force_world!r}") from None
    n = math.sqrt(fx * fx + fy * fy + fz * fz)
    if not math.isfinite(n) or n < 1e-9:
        raise ValueError(f"force_world must be a finite non-zero 3-vector, got {force_world!r}")
    cy, sy = math.cos(yaw), math.sin(yaw)
    ax = (cy * fx + sy * fy) / n
    ay = (-sy * fx + cy * fy) / n
    az = fz / n
    return math.atan2(-ay, math.sqrt(ax * ax + az * az)), math.atan2(ax, az)
