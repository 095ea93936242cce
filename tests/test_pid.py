"""PID cascade flies smooth references (up to 1.5 m/s) with payload pick and drop, without crashing."""

import math

import numpy as np
import pytest

from aermani.control.pid import PIDCascade
from aermani.sim.params import SimParams
from aermani.sim.vehicle import AerialManipulatorSim


def figure_eight(t, speed=1.5, a=1.5, z=1.5):
    """Lemniscate of Gerono in XY with smooth joint motion; peak speed `speed` at the crossing."""
    w = speed / (a * math.sqrt(2.0))
    s, c = math.sin(w * t), math.cos(w * t)
    s2, c2 = math.sin(2 * w * t), math.cos(2 * w * t)
    chi = np.array([a * s, a * s2, z, 0, 0, 0.3 * math.sin(0.2 * t), 0.6 * math.sin(0.5 * t), 1.2 + 0.4 * c])
    chi_dot = np.array([a * w * c, 2 * a * w * c2, 0, 0, 0, 0.06 * math.cos(0.2 * t),
                        0.3 * math.cos(0.5 * t), -0.4 * w * s])
    chi_ddot = np.array([-a * w * w * s, -4 * a * w * w * s2, 0, 0, 0, -0.012 * math.sin(0.2 * t),
                         -0.15 * math.sin(0.5 * t), -0.4 * w * w * c])
    return chi, chi_dot, chi_ddot


def test_pid_tracks_figure_eight_with_payload_changes():
    sim = AerialManipulatorSim(SimParams.from_dict({"effects": {"wind": True}}), seed=1)
    chi0, _, _ = figure_eight(0.0)
    sim.reset(chi0)
    pid = PIDCascade()
    errs, speeds = [], []
    for k in range(2000):  # 20 s at 100 Hz
        t = 0.01 * k
        if k == 600:
            sim.attach_payload(0.5)
        if k == 1400:
            sim.release_payload()
        ref = figure_eight(t)
        chi, chi_dot = sim.measure()
        sim.set_command(pid.command(chi, chi_dot, *ref, 0.01))
        sim.step(4)
        ct, cdt = sim.true_state()
        errs.append(np.linalg.norm(ct[:3] - ref[0][:3]))
        speeds.append(np.linalg.norm(cdt[:3]))
    errs = np.array(errs)
    assert max(speeds) > 1.3  # it really flew the fast reference
    assert errs[200:].max() < 0.35, errs.max()
    assert np.sqrt(np.mean(errs[200:] ** 2)) < 0.15
    assert abs(ct[3]) < 0.5 and abs(ct[4]) < 0.5
    sim.close()


def test_pid_holds_arm_pose_with_gravity_compensation():
    sim = AerialManipulatorSim(SimParams.from_dict({"effects": {"sensor_noise": False}}), seed=0)
    target = np.array([0, 0, 1.5, 0, 0, 0, math.radians(50), math.radians(50)])
    sim.reset(target)
    pid = PIDCascade()
    z = np.zeros(8)
    for _ in range(300):
        chi, chi_dot = sim.measure()
        sim.set_command(pid.command(chi, chi_dot, target, z, z, 0.01))
        sim.step(4)
    chi, _ = sim.true_state()
    assert np.allclose(chi[6:8], target[6:8], atol=0.03)
    assert np.linalg.norm(chi[:3] - target[:3]) < 0.1  # the arm swing shifts the base (COM conservation)
    sim.close()


def test_pid_bad_input():
    with pytest.raises(ValueError, match="mass"):
        PIDCascade(mass=0.0)
    with pytest.raises(ValueError, match="kp_pos"):
        PIDCascade(kp_pos=(1.0, -1.0, 1.0))
    with pytest.raises(ValueError, match="dt"):
        PIDCascade().command(np.zeros(8), np.zeros(8), np.zeros(8), np.zeros(8), np.zeros(8), 0.0)
