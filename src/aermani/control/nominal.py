"""First-principles nominal residual for the controller-alone baseline ("ASMC").

With H_hat = 0 the Table III gains cannot hold the vehicle up: the z row would have to supply the 29 N weight
through -Lambda_z s alone (Lambda_z = 3.5 N s/m), a steady error of ~5.6 m. The first-principles ASMC the paper
compares with (its ref. [11098573]) carries the nominal rigid-body model, so this baseline uses
    H_nom(chi, chi_ddot_d) = g_nom(chi) + (m_nom - Mbar_p) chi_ddot_d,p
the generalized gravity of the empty vehicle and arm (dV/dchi, V the potential energy of the base and arm point
masses; rows z, roll, pitch, alpha1, alpha2) plus the translational inertia the nominal Mbar lacks. No payload,
drag, downwash, coupling inertia or wind: those are what the learned residual adds.
"""

from __future__ import annotations

import numpy as np

from aermani.control.attitude import rotation_zyx
from aermani.vehicle import arm_vehicle

# This module serves the simulated arm only (it flies that vehicle): its widths and Mbar are that vehicle's.
CHI_DIM = arm_vehicle().chi_dim
MBAR = arm_vehicle().mbar_array


class NominalResidual:
    """Callable ``(chi, chi_ddot_d) -> H_nom (8,)`` from SimParams (or its dict) without payload."""

    def __init__(self, sim_params=None):
        from aermani.sim.params import SimParams

        p = sim_params if isinstance(sim_params, SimParams) else SimParams.from_dict(sim_params)
        a = p.arm
        l1, l2 = a.link_lengths
        m1, m2 = a.link_masses
        # Point masses in the arm plane: (mass, distance along link 1, distance along link 2).
        self._points = [(m1, 0.5 * l1, 0.0), (m2, l1, 0.5 * l2), (a.gripper_mass, l1, l2 + 0.5 * a.gripper_length)]
        self.mount = a.mount_offset
        self.g = p.gravity
        self.mass = p.nominal_total_mass
        self.mbar = MBAR

    def _arm_height(self, roll, pitch, a1, a2) -> float:
        """sum m_i z_i of the arm point masses relative to the base COM (world z)."""
        R = rotation_zyx(roll, pitch, 0.0)
        total = 0.0
        for m, d1, d2 in self._points:
            # Joint rotation about body +y; alpha = 0 hangs straight down, positive swings to body -x.
            x = -d1 * np.sin(a1) - d2 * np.sin(a1 + a2)
            z = -self.mount - d1 * np.cos(a1) - d2 * np.cos(a1 + a2)
            total += m * (R[2, 0] * x + R[2, 2] * z)
        return total

    def __call__(self, chi, chi_ddot_d=None) -> np.ndarray:
        chi = np.asarray(chi, float)
        H = np.zeros(CHI_DIM)
        H[2] = self.mass * self.g
        q = np.array([chi[3], chi[4], chi[6], chi[7]])
        eps = 1e-5
        for k, row in enumerate((3, 4, 6, 7)):
            dq = np.zeros(4)
            dq[k] = eps
            H[row] = self.g * (self._arm_height(*(q + dq)) - self._arm_height(*(q - dq))) / (2 * eps)
        if chi_ddot_d is not None:
            H[:3] += (self.mass - self.mbar[:3]) * np.asarray(chi_ddot_d, float)[:3]
        return H
