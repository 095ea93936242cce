"""Physics checks of the PyBullet aerial manipulator (fast: a few seconds of simulated flight each)."""

import math

import numpy as np
import pybullet as pb
import pytest

from aermani.control.attitude import desired_roll_pitch, rotation_zyx
from aermani.control.pid import PIDCascade
from aermani.conventions import check_rate_divides, euler_rate_matrix
from aermani.sim import aero
from aermani.sim.kinematics import euler_torque_to_body_moment
from aermani.sim.params import SimParams
from aermani.sim.urdf import GRIPPER
from aermani.sim.vehicle import AerialManipulatorSim, _euler

G = 9.81
HOVER = np.array([0.0, 0.0, 1.5, 0.0, 0.0, 0.0, 0.0, math.pi / 2])
Z8 = np.zeros(8)


def clean_params(**effects) -> SimParams:
    """No aerodynamics, no noise: the physics base only."""
    e = dict(drag=False, downwash=False, ground_effect=False, wind=False, sensor_noise=False, latency=False)
    e.update(effects)
    return SimParams.from_dict({"effects": e})


@pytest.fixture
def sim():
    s = AerialManipulatorSim(clean_params(), seed=0)
    yield s
    s.close()


def fly(sim, pid, seconds, chi_d=HOVER):
    """PID at 100 Hz, physics at 400 Hz; returns the mean total rotor thrust over the last second."""
    n = int(round(seconds * 100))
    total = []
    for k in range(n):
        chi, chi_dot = sim.measure()
        sim.set_command(pid.command(chi, chi_dot, chi_d, Z8, Z8, 0.01))
        sim.step(4)
        if k >= n - 100:
            total.append(sim.motor_thrusts.sum())
    return float(np.mean(total))


def test_hover_thrust_equals_weight(sim):
    sim.reset(HOVER)
    thrust = fly(sim, PIDCascade(), 6.0)
    weight = sim.total_mass * G
    assert abs(thrust - weight) / weight < 0.01
    chi, _ = sim.true_state()
    assert np.allclose(chi[:3], HOVER[:3], atol=0.05)
    assert sim.max_total_thrust == pytest.approx(3.3 * G / 0.45, rel=1e-3)  # 300 g hover at 45 % of max


def test_payload_attach_and_release_change_hover_thrust(sim):
    sim.reset(HOVER)
    pid = PIDCascade()
    base = fly(sim, pid, 5.0)
    m = 0.3
    sim.attach_payload(m)
    assert sim.payload_attached and sim.payload_mass == m
    assert sim.total_mass == pytest.approx(3.0 + m)
    loaded = fly(sim, pid, 8.0)
    assert abs((loaded - base) - m * G) / (m * G) < 0.02
    sim.release_payload()
    assert not sim.payload_attached and sim.payload_mass == 0.0
    after = fly(sim, pid, 8.0)
    assert abs(after - base) / base < 0.01


def test_zero_thrust_free_fall(sim):
    sim.reset(np.array([0, 0, 50.0, 0.1, -0.1, 0.3, 0.2, 1.0]), motor_thrust=0.0)
    sim.set_command(Z8)
    sim.step(40)
    acc = sim.true_accel()
    assert acc[2] == pytest.approx(-G, rel=0.01)
    assert np.allclose(acc[:2], 0.0, atol=0.01 * G)
    assert np.all(sim.motor_thrusts == 0.0)


def test_joint_torque_moves_arm_and_gravity_acts(sim):
    # rotors off (free fall): gravity gives no relative motion, a joint torque does
    start = np.array([0, 0, 50.0, 0, 0, 0, 0.0, 0.0])
    sim.reset(start, motor_thrust=0.0)
    sim.set_command(Z8)
    sim.step(40)
    chi, _ = sim.true_state()
    assert abs(chi[6]) < 1e-3 and abs(chi[7]) < 1e-3
    sim.reset(start, motor_thrust=0.0)
    tau = Z8.copy()
    tau[6] = 1.0
    sim.set_command(tau)
    sim.step(40)
    chi, chi_dot = sim.true_state()
    assert chi[6] > 0.05 and chi_dot[6] > 0.5
    # hovering with zero joint torque: gravity swings a raised arm back towards hanging
    sim.reset(np.array([0, 0, 1.5, 0, 0, 0, 0.6, 0.0]))
    hold = Z8.copy()
    hold[2] = sim.total_mass * G
    sim.set_command(hold)
    sim.step(20)
    chi, chi_dot = sim.true_state()
    assert chi_dot[6] < -0.3 and chi[6] < 0.6


def test_joint_torque_is_clipped_to_servo_limit(sim):
    sim.reset(np.array([0, 0, 50.0, 0, 0, 0, 0.0, 0.0]), motor_thrust=0.0)
    tau = Z8.copy()
    tau[6] = 100.0
    sim.set_command(tau)
    sim.step(1)
    a_big = sim.true_accel()[6]
    sim.reset(np.array([0, 0, 50.0, 0, 0, 0, 0.0, 0.0]), motor_thrust=0.0)
    tau[6] = sim.params.arm.torque_limit
    sim.set_command(tau)
    sim.step(1)
    assert sim.true_accel()[6] == pytest.approx(a_big, rel=1e-6)


def test_seed_determinism():
    def run(seed):
        s = AerialManipulatorSim(SimParams.from_dict({"effects": {"wind": True}}), seed=seed)
        s.reset(HOVER)
        pid = PIDCascade()
        out = []
        for _ in range(50):
            chi, chi_dot = s.measure()
            out.append(np.concatenate([chi, chi_dot]))
            s.set_command(pid.command(chi, chi_dot, HOVER, Z8, Z8, 0.01))
            s.step(4)
        s.close()
        return np.array(out)

    a, b, c = run(3), run(3), run(4)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


def test_bad_inputs(sim):
    for m in (-0.1, 0.51, float("nan")):
        with pytest.raises(ValueError, match="payload mass"):
            sim.attach_payload(m)
    sim.attach_payload(0.2)
    with pytest.raises(ValueError, match="already attached"):
        sim.attach_payload(0.1)
    with pytest.raises(ValueError, match="tau"):
        sim.set_command(np.zeros(7))
    with pytest.raises(ValueError, match="n_substeps"):
        sim.step(0)
    with pytest.raises(ValueError, match="physics_hz"):
        SimParams.from_dict({"physics_hz": 0})
    with pytest.raises(ValueError, match="physics_hz"):
        SimParams.from_dict({"physics_hz": -400})
    with pytest.raises(ValueError, match="base_mass"):
        SimParams.from_dict({"vehicle": {"base_mass": -1.0}})
    with pytest.raises(ValueError, match="link_masses"):
        SimParams.from_dict({"arm": {"link_masses": [0.25, -0.2]}})
    with pytest.raises(ValueError, match="unknown"):
        SimParams.from_dict({"vehicle": {"mass": 3.0}})
    with pytest.raises(ValueError, match="integer multiple"):
        check_rate_divides(400, 120, "physics_hz", "log_hz")
    assert check_rate_divides(400, 100, "physics_hz", "log_hz") == 4


def test_urdf_inertias_loaded_from_file(sim):
    p = sim.params
    masses = [pb.getDynamicsInfo(sim.robot, i, physicsClientId=sim.client)[0] for i in (-1, 0, 1, 2)]
    assert masses == pytest.approx([p.vehicle.base_mass, *p.arm.link_masses, p.arm.gripper_mass])
    base_inertia = pb.getDynamicsInfo(sim.robot, -1, physicsClientId=sim.client)[2]
    assert base_inertia == pytest.approx(p.vehicle.base_inertia)
    link1 = pb.getDynamicsInfo(sim.robot, 0, physicsClientId=sim.client)[2]
    assert link1[1] > p.arm.armature[0]  # reflected servo inertia present about the joint axis
    assert sim.total_mass == pytest.approx(3.0)


def test_euler_conventions_match_pybullet():
    rng = np.random.default_rng(0)
    for _ in range(20):
        eta = rng.uniform([-1.2, -1.2, -3.0], [1.2, 1.2, 3.0])
        q = pb.getQuaternionFromEuler(eta.tolist())
        assert np.allclose(_euler(q), pb.getEulerFromQuaternion(q), atol=1e-9)
        assert np.allclose(_euler(q), eta, atol=1e-9)
        R_pb = np.array(pb.getMatrixFromQuaternion(q)).reshape(3, 3)
        assert np.allclose(rotation_zyx(*eta), R_pb, atol=1e-9)


def test_desired_roll_pitch_round_trip():
    rng = np.random.default_rng(1)
    for _ in range(200):
        roll, pitch, yaw = rng.uniform([-1.0, -1.0, -math.pi], [1.0, 1.0, math.pi])
        force = rng.uniform(5, 60) * rotation_zyx(roll, pitch, yaw)[:, 2]
        r, p = desired_roll_pitch(force, yaw)
        assert r == pytest.approx(roll, abs=1e-9) and p == pytest.approx(pitch, abs=1e-9)
    with pytest.raises(ValueError):
        desired_roll_pitch([0.0, 0.0, 0.0], 0.0)


def test_euler_torque_to_body_moment_is_w_inverse_transpose():
    rng = np.random.default_rng(2)
    for _ in range(50):
        roll, pitch = rng.uniform(-1.2, 1.2, 2)
        tau = rng.normal(size=3)
        eta_dot = rng.normal(size=3)
        W = euler_rate_matrix(roll, pitch)
        M = np.array(euler_torque_to_body_moment(roll, pitch, *tau))
        assert np.allclose(M, np.linalg.solve(W.T, tau), atol=1e-9)
        # same power: body moment . body rate == Euler torque . Euler rate
        assert M @ (W @ eta_dot) == pytest.approx(tau @ eta_dot, abs=1e-9)


def test_euler_torque_command_gives_matching_euler_acceleration(sim):
    """A pure tau_eta on a tilted, rotor-balanced vehicle: power tau . eta_dot_dot direction is positive."""
    chi0 = np.array([0, 0, 50.0, 0.3, -0.2, 0.5, 0.0, 0.0])
    for axis in range(3):
        sim.reset(chi0, motor_thrust=5.0)
        tau = Z8.copy()
        tau[2] = 20.0
        tau[3 + axis] = 0.3
        sim.set_command(tau)
        sim.step(1)  # motor lag: one step is enough to see the sign
        acc = sim.true_accel()[3:6]
        assert acc[axis] > 0
        assert acc[axis] == pytest.approx(np.max(np.abs(acc)))


def test_end_effector_matches_pybullet(sim):
    sim.reset(np.array([0.3, -0.2, 1.0, 0.1, 0.2, 0.4, 0.7, 0.8]))
    ls = pb.getLinkState(sim.robot, GRIPPER, computeForwardKinematics=1, physicsClientId=sim.client)
    R = np.array(pb.getMatrixFromQuaternion(ls[1])).reshape(3, 3)
    ee = np.array(ls[0]) + R @ np.array([0, 0, -0.5 * sim.params.arm.gripper_length])
    assert np.allclose(sim.end_effector_position(), ee, atol=1e-6)


def test_effects_switch_by_name_and_act():
    # ground effect: gain > 1 near the floor, -> 1 far from it
    assert aero.ground_effect_gain(0.2 / 0.178, 0.5) > 1.05
    assert aero.ground_effect_gain(5.0 / 0.178, 0.5) == pytest.approx(1.0, abs=1e-3)
    # downwash: a hanging arm sees none, an arm reaching under the front rotors most
    dw = aero.Downwash(((0.23, 0.23), (-0.23, 0.23), (-0.23, -0.23), (0.23, -0.23)), 0.178, 0.4, 1.0)
    th = (7.4,) * 4
    assert dw.wrench(th, 0.0, 0.0, 0.18, 0.18)[0] == 0.0
    tucked = dw.wrench(th, 0.0, math.pi / 2, 0.18, 0.18)
    reach = dw.wrench(th, -math.pi / 2, 0.0, 0.18, 0.18)
    assert reach[0] < tucked[0] < 0.0
    # pushing a forward-reaching arm (+x) down swings it back towards hanging: positive torque about +y
    assert reach[2] > 0 and reach[3] > 0 and tucked[3] < 0
    # drag on: a moving vehicle decelerates; drag off: it does not
    for on in (False, True):
        s = AerialManipulatorSim(clean_params(drag=on), seed=0)
        s.reset(HOVER, chi_dot0=np.array([2.0, 0, 0, 0, 0, 0, 0, 0]))
        hold = Z8.copy()
        hold[2] = s.total_mass * G
        s.set_command(hold)
        s.step(1)
        ax = s.true_accel()[0]
        lin, quad = s.params.aero.drag_linear[0], s.params.aero.drag_quadratic[0]
        drag = (lin * 2 + quad * 4) if on else 0.0
        # drag acts on the base; the hanging arm lags, so the base sees between F/m_total and F/m_base
        assert -drag / s.params.vehicle.base_mass - 1e-3 <= ax <= -0.95 * drag / s.total_mass + 1e-3
        s.close()


def test_command_latency_delays_the_command():
    p = clean_params(latency=True)
    s = AerialManipulatorSim(p, seed=0)
    s.reset(np.array([0, 0, 50.0, 0, 0, 0, 0.0, 0.0]), motor_thrust=0.0)
    tau = Z8.copy()
    tau[6] = 1.0
    s.set_command(tau)
    s.step(p.latency_steps)
    assert s.true_state()[1][6] == 0.0
    s.step(1)
    assert s.true_state()[1][6] > 0.0
    s.close()


def test_sensor_noise_levels():
    s = AerialManipulatorSim(SimParams(), seed=0)
    s.reset(HOVER)
    chi, chi_dot = s.true_state()
    errs = np.array([np.concatenate(s.measure()) - np.concatenate([chi, chi_dot]) for _ in range(2000)])
    std = errs.std(axis=0)
    sp = s.params.sensors
    assert std[0] == pytest.approx(sp.position_std, rel=0.1)
    assert std[6] == pytest.approx(sp.joint_std, rel=0.1)
    assert std[11] == pytest.approx(sp.rate_std, rel=0.1)
    s.close()


def test_reset_round_trips_state_through_world_angular_velocity(sim):
    chi0 = np.array([0.2, -0.1, 1.2, 0.3, -0.4, 2.0, 0.5, -0.7])
    chi_dot0 = np.array([0.5, -0.2, 0.1, 0.4, -0.3, 0.8, 1.0, -0.5])
    sim.reset(chi0, chi_dot0)
    chi, chi_dot = sim.true_state()
    assert np.allclose(chi, chi0, atol=1e-9)
    assert np.allclose(chi_dot, chi_dot0, atol=1e-9)
    chi_m, chi_dot_m = sim.measure()  # clean params: no noise
    assert np.array_equal(chi_m, chi) and np.array_equal(chi_dot_m, chi_dot)


def test_two_clients_are_independent():
    def fly_alone(other=None):
        s = AerialManipulatorSim(clean_params(), seed=0)
        s.reset(HOVER)
        pid = PIDCascade()
        for _ in range(50):
            chi, chi_dot = s.measure()
            s.set_command(pid.command(chi, chi_dot, HOVER + 0.2, Z8, Z8, 0.01))
            s.step(4)
            if other is not None:  # interleave a second client doing something else
                other.set_command(np.ones(8))
                other.step(3)
        out = np.concatenate(s.true_state())
        s.close()
        return out

    alone = fly_alone()
    other = AerialManipulatorSim(clean_params(), seed=5)
    other.attach_payload(0.4)
    assert np.array_equal(fly_alone(other), alone)
    other.close()


def test_arm_gravity_torques_are_minus_potential_gradient():
    from aermani.sim.kinematics import arm_gravity_torques

    l1, l2, m1, m2, mt, td = 0.18, 0.18, 0.25, 0.2, 0.1, 0.205

    def potential(a1, a2, g):
        pts = [(m1, 0.5 * l1, 0.0), (m2, l1, 0.5 * l2), (mt, l1, td)]
        v = 0.0
        for m, d1, d2 in pts:
            x = -d1 * math.sin(a1) - d2 * math.sin(a1 + a2)
            z = -d1 * math.cos(a1) - d2 * math.cos(a1 + a2)
            v -= m * (g[0] * x + g[2] * z)
        return v

    rng = np.random.default_rng(3)
    for _ in range(10):
        a1, a2 = rng.uniform(-2, 2, 2)
        g = rotation_zyx(*rng.uniform(-0.5, 0.5, 3)).T @ np.array([0, 0, -G])
        eps = 1e-6
        num = [-(potential(a1 + eps, a2, g) - potential(a1 - eps, a2, g)) / (2 * eps),
               -(potential(a1, a2 + eps, g) - potential(a1, a2 - eps, g)) / (2 * eps)]
        assert np.allclose(arm_gravity_torques(a1, a2, g, l1, l2, m1, m2, mt, td), num, atol=1e-6)
