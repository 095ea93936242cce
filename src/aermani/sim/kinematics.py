"""Planar 2R arm kinematics in the body frame (plain floats: called every physics step).

Joint convention: both joints rotate about body +y; alpha1 = 0 hangs link 1 straight down, alpha = (0, pi/2) is tucked.
A link at absolute angle a = alpha1 (+ alpha2) points along u(a) = (-sin a, 0, -cos a) in body axes.
"""

from __future__ import annotations

import math


def arm_geometry(alpha1: float, alpha2: float, mount: float, l1: float, l2: float):
    """Body-frame (x, z) of joint 1, joint 2 and the link-2 tip, plus sin/cos of the two absolute link angles."""
    s1, c1 = math.sin(alpha1), math.cos(alpha1)
    a12 = alpha1 + alpha2
    s12, c12 = math.sin(a12), math.cos(a12)
    j1 = (0.0, -mount)
    j2 = (-l1 * s1, -mount - l1 * c1)
    tip = (j2[0] - l2 * s12, j2[1] - l2 * c12)
    return j1, j2, tip, (s1, c1), (s12, c12)


def end_effector_body(alpha1: float, alpha2: float, mount: float, l1: float, l2: float, grip: float):
    """Grasp point (x, 0, z) in body axes relative to the base COM."""
    _, j2, _, _, (s12, c12) = arm_geometry(alpha1, alpha2, mount, l1, l2)
    r = l2 + grip
    return (j2[0] - r * s12, 0.0, j2[1] - r * c12)


def arm_gravity_torques(alpha1, alpha2, g_body, l1, l2, m1, m2, m_tip, tip_dist):
    """Joint torques (about +y) that gravity exerts on the arm, for gravity vector g_body (3,) in body axes.

    m_tip sits at tip_dist beyond joint 2 along link 2 (gripper COM, optionally payload lumped in)."""
    gx, gz = g_body[0], g_body[2]
    s1, c1 = math.sin(alpha1), math.cos(alpha1)
    s12, c12 = math.sin(alpha1 + alpha2), math.cos(alpha1 + alpha2)

    # torque_y of force m*g at offset r = d*u(a) from a joint: m * (r_z gx - r_x gz) = m*d*(-c gx + s gz)
    k12 = -c12 * gx + s12 * gz
    tau2 = (m2 * 0.5 * l2 + m_tip * tip_dist) * k12
    # joint 1 sees link 1 plus everything beyond joint 2 (offset l1*u1 to joint 2)
    tau1 = (m1 * 0.5 * l1 + (m2 + m_tip) * l1) * (-c1 * gx + s1 * gz) + tau2
    return tau1, tau2


def euler_torque_to_body_moment(roll: float, pitch: float, t1: float, t2: float, t3: float):
    """M_b = W^-T tau_eta in closed form (Z-Y-X W of conventions.euler_rate_matrix); pitch clamped off +-90 deg.

    W^T M = tau gives M_x = tau_1 and a rotation by roll of (tau_2, (tau_3 + sin(pitch) tau_1) / cos(pitch))."""
    sr, cr = math.sin(roll), math.cos(roll)
    sp, cp = math.sin(pitch), math.cos(pitch)
    cp = math.copysign(max(abs(cp), 1e-3), cp)
    b = (t3 + sp * t1) / cp
    return t1, cr * t2 + sr * b, -sr * t2 + cr * b
