"""URDF of the aerial manipulator, generated from SimParams (one source of truth for masses and lengths).

Links: base (frame + landing gear collision boxes), link1, link2 (revolute about +y), gripper (fixed at the link-2 tip).
Every link has an explicit <inertial>; the loader must pass URDF_USE_INERTIA_FROM_FILE.
"""

from __future__ import annotations

import math

from .params import SimParams

JOINT1, JOINT2, GRIPPER = 0, 1, 2  # PyBullet link/joint indices


def _rod_inertia(m: float, length: float, radius: float) -> tuple[float, float, float]:
    """Solid cylinder along z: (Ixx, Iyy, Izz) about its COM."""
    ixx = m * (3 * radius**2 + length**2) / 12.0
    return ixx, ixx, 0.5 * m * radius**2


def link_inertias(p: SimParams) -> list[tuple[float, float, float]]:
    """Principal inertias of link1, link2 with the reflected servo inertia (armature) added about y.

    Adding only to Iyy would break Ixx + Izz >= Iyy for a slender link (PyBullet then silently zeroes the inertia),
    so the armature is added as a thin disc about y (Iyy + a, Ixx + a/2, Izz + a/2): the triangle inequality holds.
    Side effect (PyBullet has no joint armature): the extra inertia also counts when the arm is held rigid, so the
    vehicle's pitch inertia grows by sum(a) and its roll and yaw inertia by sum(a)/2."""
    out = []
    for m, length, arm in zip(p.arm.link_masses, p.arm.link_lengths, p.arm.armature):
        ixx, iyy, izz = _rod_inertia(m, length, 0.012)
        out.append((ixx + arm / 2, iyy + arm, izz + arm / 2))
    return out


def _check_triangle(name: str, i: tuple[float, float, float]) -> None:
    a, b, c = i
    if a + b < c or a + c < b or b + c < a or min(i) <= 0:
        raise ValueError(f"inertia of {name} {i} violates the triangle inequality")


def _inertial(m: float, xyz: tuple, inertia: tuple, name: str) -> str:
    _check_triangle(name, inertia)
    ixx, iyy, izz = inertia
    return (
        f'<inertial><origin xyz="{xyz[0]:.6g} {xyz[1]:.6g} {xyz[2]:.6g}" rpy="0 0 0"/><mass value="{m:.9g}"/>'
        f'<inertia ixx="{ixx:.9g}" ixy="0" ixz="0" iyy="{iyy:.9g}" iyz="0" izz="{izz:.9g}"/></inertial>'
    )


def _box(xyz: tuple, size: tuple, visual: bool = True) -> str:
    o = f'<origin xyz="{xyz[0]:.6g} {xyz[1]:.6g} {xyz[2]:.6g}" rpy="0 0 0"/>'
    g = f'<geometry><box size="{size[0]:.6g} {size[1]:.6g} {size[2]:.6g}"/></geometry>'
    return f"<collision>{o}{g}</collision>" + (f"<visual>{o}{g}</visual>" if visual else "")


def build_urdf(p: SimParams) -> str:
    v, a = p.vehicle, p.arm
    d = v.arm_length / math.sqrt(2.0)
    gh = v.gear_height
    base_geom = _box((0, 0, 0), (0.2, 0.2, 0.08))
    # rotor arms (visual only) and four landing-gear feet (collision) reaching gear_height below the COM
    for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
        o = f'<origin xyz="{sx * d / 2:.4f} {sy * d / 2:.4f} 0" rpy="0 0 {math.atan2(sy, sx):.4f}"/>'
        base_geom += f'<visual>{o}<geometry><box size="{v.arm_length:.4f} 0.02 0.02"/></geometry></visual>'
        base_geom += _box((sx * 0.15, sy * 0.15, -gh / 2), (0.02, 0.02, gh))
    l1, l2 = a.link_lengths
    i1, i2 = link_inertias(p)
    gm = a.gripper_mass
    g_len = a.gripper_length
    ig = (gm * (3 * 0.02**2 + g_len**2) / 12.0,) * 2 + (0.5 * gm * 0.02**2,)
    ig = (ig[0] + 1e-6, ig[1] + 1e-6, ig[2] + 1e-6)
    lim = a.joint_limit
    link1 = _inertial(a.link_masses[0], (0, 0, -l1 / 2), i1, "link1") + _box((0, 0, -l1 / 2), (0.024, 0.024, l1))
    link2 = _inertial(a.link_masses[1], (0, 0, -l2 / 2), i2, "link2") + _box((0, 0, -l2 / 2), (0.024, 0.024, l2))
    gripper = _inertial(gm, (0, 0, -g_len / 2), ig, "gripper") + _box((0, 0, -g_len / 2), (0.04, 0.04, g_len))
    return f"""<?xml version="1.0"?>
<robot name="aerial_manipulator">
  <link name="base">{_inertial(v.base_mass, (0, 0, 0), v.base_inertia, "base")}{base_geom}</link>
  <link name="link1">{link1}</link>
  <link name="link2">{link2}</link>
  <link name="gripper">{gripper}</link>
  <joint name="joint1" type="revolute"><parent link="base"/><child link="link1"/>
    <origin xyz="0 0 {-a.mount_offset:.6g}" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="{-lim}" upper="{lim}" effort="{a.torque_limit}" velocity="100"/></joint>
  <joint name="joint2" type="revolute"><parent link="link1"/><child link="link2"/>
    <origin xyz="0 0 {-l1:.6g}" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="{-lim}" upper="{lim}" effort="{a.torque_limit}" velocity="100"/></joint>
  <joint name="gripper_mount" type="fixed"><parent link="link2"/><child link="gripper"/>
    <origin xyz="0 0 {-l2:.6g}" rpy="0 0 0"/></joint>
</robot>
"""
