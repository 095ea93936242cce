"""PyBullet aerial manipulator: X quadrotor with a 2R arm and gripper under the base (docs/design.md §3).

Joint convention: both arm joints rotate about body +y (arm moves in the body x-z plane). alpha1 = 0 means link 1
hangs straight down; alpha = (0, 90 deg) is "tucked" (link 2 horizontal, towards body -x); positive angles swing the
chain towards body -x (right-hand rule about +y).

Actuation: the generalized command tau (8) is zero-order held. When it takes effect (immediately, or latency_steps
physics steps later), thrust = F_world . b3 and body moments M_b = W^-T tau_eta are mixed to the 4 rotors with
saturation [0, max_motor_thrust] (yaw authority given up first); each rotor thrust follows its command with a
first-order lag. Rotor thrust is modelled directly (f = kT w^2 makes the thrust state equivalent to w^2); the yaw
reaction torque is yaw_torque_coeff * thrust. Joint torques are clipped to the servo limit. The summed rotor wrench,
drag, downwash and ground effect are applied as ONE base force + torque in the base frame every physics step
(external forces last one stepSimulation), joint torques by one TORQUE_CONTROL call. State-dependent terms (drag,
ground-effect gains, downwash geometry, gusts, servo damping) are refreshed every `aero_every` physics steps (default
4, i.e. 100 Hz at 400 Hz physics) and held in between; rotor thrust, its lag and everything PyBullet integrates run
at the full physics rate. aero_every = 1 refreshes every step (3 state reads per physics step instead of one in 4).

Rotors (X, body axes): 0 (+x,+y) and 2 (-x,-y) spin CCW seen from above (reaction torque -z), 1 (-x,+y), 3 (+x,-y) CW.
"""

from __future__ import annotations

import math
import os
import tempfile
from collections import deque

import numpy as np

from . import aero
from .kinematics import end_effector_body, euler_torque_to_body_moment
from .params import SimParams
from .urdf import GRIPPER, JOINT1, JOINT2, build_urdf



def _import_pybullet():
    """pybullet's C module prints its build date to stderr on import, once in every process (each data-generation
    and flight worker): the import runs with file descriptor 2 on /dev/null."""
    import sys

    sys.stderr.flush()
    try:
        saved, sink = os.dup(2), os.open(os.devnull, os.O_WRONLY)
    except OSError:  # no stderr to protect
        import pybullet

        return pybullet
    try:
        os.dup2(sink, 2)
        import pybullet
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(sink)
    return pybullet


pb = _import_pybullet()
_JOINTS = [JOINT1, JOINT2]
_YAW_SIGN = (-1.0, 1.0, -1.0, 1.0)


def _rot(q):
    """Rotation matrix rows from quaternion (x, y, z, w)."""
    x, y, z, w = q
    return (
        (1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
        (2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
        (2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)),
    )


def _euler(q):
    """Z-Y-X (roll, pitch, yaw), identical to pybullet.getEulerFromQuaternion."""
    x, y, z, w = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    sp = 2 * (w * y - z * x)
    pitch = math.asin(max(-1.0, min(1.0, sp)))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


class AerialManipulatorSim:
    def __init__(self, params: SimParams | None = None, seed: int = 0, gui: bool = False):
        if params is None:
            params = SimParams()
        elif isinstance(params, dict) or hasattr(params, "keys"):
            params = SimParams.from_dict(params)
        if not isinstance(params, SimParams):
            raise ValueError(f"params must be a SimParams or a mapping, got {type(params).__name__}")
        self.params = p = params
        self.dt = p.dt
        self.seed = int(seed)
        ss = np.random.SeedSequence(self.seed)
        self._rng_sensor, self._rng_wind = (np.random.default_rng(s) for s in ss.spawn(2))

        self.client = c = pb.connect(pb.GUI if gui else pb.DIRECT)
        pb.setGravity(0, 0, -p.gravity, physicsClientId=c)
        pb.setPhysicsEngineParameter(
            fixedTimeStep=self.dt, numSubSteps=0, numSolverIterations=int(p.solver_iterations),
            deterministicOverlappingPairs=1, physicsClientId=c,
        )
        plane = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c)
        self.plane = pb.createMultiBody(0, plane, physicsClientId=c)
        fd, path = tempfile.mkstemp(suffix=".urdf", prefix="aermani_")
        with os.fdopen(fd, "w") as f:
            f.write(build_urdf(p))
        try:
            self.robot = pb.loadURDF(
                path, [0, 0, 1], flags=pb.URDF_USE_INERTIA_FROM_FILE, useFixedBase=False, physicsClientId=c
            )
        finally:
            os.unlink(path)
        for link in (-1, JOINT1, JOINT2, GRIPPER):
            pb.changeDynamics(self.robot, link, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0,
                              physicsClientId=c)
        pb.setJointMotorControlArray(self.robot, _JOINTS, pb.VELOCITY_CONTROL, forces=[0.0, 0.0], physicsClientId=c)
        self._payload_shape = pb.createCollisionShape(
            pb.GEOM_BOX, halfExtents=[p.payload.size / 2] * 3, physicsClientId=c
        )

        v = p.vehicle
        d = v.arm_length / math.sqrt(2.0)
        self._rotor_xy = ((d, d), (-d, d), (-d, -d), (d, -d))
        self._d = d
        self._kappa = v.yaw_torque_coeff
        self._fmax = v.max_motor_thrust
        self._lag = 1.0 - math.exp(-self.dt / v.motor_time_constant)
        self._downwash = aero.Downwash(self._rotor_xy, v.rotor_radius, p.aero.downwash_coeff, p.aero.downwash_width)
        # gusts are advanced with the other state-dependent terms, every aero_every physics steps
        self._gusts = aero.Gusts(self._rng_wind, p.aero.gust_std, p.aero.gust_time_constant, self.dt * p.aero_every)
        s = p.sensors
        self._noise_std = np.array(
            [s.position_std] * 3 + [s.attitude_std] * 3 + [s.joint_std] * 2
            + [s.velocity_std] * 3 + [s.rate_std] * 3 + [s.joint_rate_std] * 2
        )
        self._payload_body = None
        self._payload_cid = None
        self.payload_mass = 0.0
        self.payload_attached = False
        self.reset(np.array([0, 0, 1.0, 0, 0, 0, 0, math.pi / 2]))

    # ------------------------------------------------------------------ lifecycle
    def reset(self, chi0, chi_dot0=None, motor_thrust: float | None = None) -> None:
        """Place the robot at chi0 (with Euler-rate chi_dot0), detach any payload, set time 0.

        Rotor thrusts start at motor_thrust each (default: hover of the unloaded vehicle) and the held command is
        the hover command F = m g e3, zero torques."""
        chi0 = self._vec8(chi0, "chi0")
        chi_dot0 = np.zeros(8) if chi_dot0 is None else self._vec8(chi_dot0, "chi_dot0")
        if self.payload_attached:
            self.release_payload()
        c, r = self.client, self.robot
        q = pb.getQuaternionFromEuler(chi0[3:6].tolist())
        pb.resetBasePositionAndOrientation(r, chi0[:3].tolist(), q, physicsClientId=c)
        R = _rot(q)
        omega_b = self._W(chi0[3], chi0[4]) @ chi_dot0[3:6]
        omega_w = [sum(R[i][k] * omega_b[k] for k in range(3)) for i in range(3)]
        pb.resetBaseVelocity(r, chi_dot0[:3].tolist(), omega_w, physicsClientId=c)
        for j in _JOINTS:
            pb.resetJointState(r, j, float(chi0[6 + j]), float(chi_dot0[6 + j]), physicsClientId=c)
        hover = self.total_mass * self.params.gravity
        f0 = hover / 4.0 if motor_thrust is None else float(motor_thrust)
        if not 0.0 <= f0 <= self._fmax:
            raise ValueError(f"motor_thrust must be in [0, {self._fmax}] N, got {motor_thrust}")
        self._f = [f0] * 4
        self._fc = [f0] * 4
        self._tj = [0.0, 0.0]
        self._thrusts = [f0] * 4
        self.time = 0.0
        self._steps = 0
        self._gusts.reset()
        hold = np.zeros(8)
        hold[2] = hover
        self._queue = deque()
        self._pending = None
        self._tau = hold
        self._accel_ref = None
        self._aero = None
        self._raw = None
        self._read()
        self._apply_tau(hold)

    def close(self) -> None:
        if self.client is not None and pb.isConnected(self.client):
            pb.disconnect(self.client)
        self.client = None

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass

    # ------------------------------------------------------------------ command
    def set_command(self, tau) -> None:
        tau = self._vec8(tau, "tau")
        if self.params.effects.latency and self.params.latency_steps > 0:
            self._queue.append((self._steps + self.params.latency_steps, tau))
        else:
            self._pending = tau

    def _apply_tau(self, tau) -> None:
        """Generalized command -> rotor thrust commands and joint torques, with the state at the moment it acts."""
        self._tau = tau
        x, y, z, w = self._raw[1]
        b3x, b3y, b3z = 2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y)
        t0, t1, t2, t3, t4, t5, t6, t7 = tau.tolist()
        T = t0 * b3x + t1 * b3y + t2 * b3z  # F_world . b3
        roll = math.atan2(2 * (w * x + y * z), b3z)
        pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
        mx, my, mz = euler_torque_to_body_moment(roll, pitch, t3, t4, t5)
        d, kap = self._d, self._kappa
        base = []
        for rx, ry in self._rotor_xy:
            base.append(T / 4.0 + (ry * mx - rx * my) / (4 * d * d))
        yaw = [s * mz / (4 * kap) for s in _YAW_SIGN]
        # largest share of the yaw moment that keeps every rotor inside [0, fmax]; then clip the rest
        k = 1.0
        for f0, fy in zip(base, yaw):
            if fy > 0 and f0 + fy > self._fmax:
                k = min(k, max(0.0, (self._fmax - f0) / fy))
            elif fy < 0 and f0 + fy < 0.0:
                k = min(k, max(0.0, -f0 / fy))
        fmax = self._fmax
        self._fc = [min(fmax, max(0.0, f0 + k * fy)) for f0, fy in zip(base, yaw)]
        lim = self.params.arm.torque_limit
        self._tj = [min(lim, max(-lim, t6)), min(lim, max(-lim, t7))]

    # ------------------------------------------------------------------ physics
    def _read(self):
        c, r = self.client, self.robot
        pos, orn = pb.getBasePositionAndOrientation(r, physicsClientId=c)
        lin, ang = pb.getBaseVelocity(r, physicsClientId=c)
        js = pb.getJointStates(r, _JOINTS, physicsClientId=c)
        self._raw = (pos, orn, lin, ang, (js[0][0], js[1][0]), (js[0][1], js[1][1]))
        return self._raw

    def step(self, n_substeps: int = 1) -> None:
        if int(n_substeps) != n_substeps or n_substeps < 1:
            raise ValueError(f"n_substeps must be an integer >= 1, got {n_substeps!r}")
        # Hot loop: plain floats and local names; 3 state reads + 4 PyBullet calls per physics step.
        p = self.params
        eff = p.effects
        c, r = self.client, self.robot
        a, v, ae = p.arm, p.vehicle, p.aero
        l1, l2 = a.link_lengths
        jdamp = a.joint_damping
        lag, d, kap = self._lag, self._d, self._kappa
        use_drag, use_dw, use_ge, use_wind = eff.drag, eff.downwash, eff.ground_effect, eff.wind
        drag_lin, drag_quad, body_drag = ae.drag_linear, ae.drag_quadratic, aero.body_drag
        ge_gain = aero.ground_effect_gain
        wm0, wm1, wm2 = ae.wind_mean
        rh, inv_rr, ge_min = v.rotor_height, 1.0 / v.rotor_radius, ae.ground_effect_min_ratio
        dw_geom = self._downwash.geometry
        gusts, gust = self._gusts.step, self._gusts.g
        queue = self._queue
        f = self._f
        link_frame, torque_mode = pb.LINK_FRAME, pb.TORQUE_CONTROL
        apply_force, apply_torque = pb.applyExternalForce, pb.applyExternalTorque
        set_motors, step_sim = pb.setJointMotorControlArray, pb.stepSimulation
        zero3 = (0.0, 0.0, 0.0)
        get_pose, get_vel, get_joints = pb.getBasePositionAndOrientation, pb.getBaseVelocity, pb.getJointStates
        joints = _JOINTS
        raw = self._raw
        aero_every = p.aero_every
        cache = self._aero
        n = int(n_substeps)
        for i in range(n):
            steps = self._steps
            aero_now = cache is None or steps % aero_every == 0
            if queue and queue[0][0] <= steps:
                while queue and queue[0][0] <= steps:
                    self._pending = queue.popleft()[1]
            if raw is None and (i == 0 or aero_now or self._pending is not None):
                pos, orn = get_pose(r, physicsClientId=c)
                lin, ang = get_vel(r, physicsClientId=c)
                js0, js1 = get_joints(r, joints, physicsClientId=c)
                raw = self._raw = (pos, orn, lin, ang, (js0[0], js1[0]), (js0[1], js1[1]))
            if i == 0:
                self._accel_ref = (raw, steps)
            if self._pending is not None:
                self._apply_tau(self._pending)  # reads self._raw: the state when the command acts
                self._pending = None
            if aero_now:
                # State-dependent terms, refreshed every aero_every physics steps (rotor thrust itself is not held).
                pos, orn, lin, ang, q, qd = raw
                x, y, z, w = orn
                r20, r21, r22 = 2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)
                g0 = g1 = g2 = g3 = 1.0
                if use_ge:
                    # Cheeseman-Bennett per rotor: gain = 1 / (1 - (R / 4h)^2), h clamped at ge_min * R
                    hz = pos[2] + r22 * rh
                    ax, ay = r20 * d, r21 * d
                    g0 = ge_gain((hz + ax + ay) * inv_rr, ge_min)
                    g1 = ge_gain((hz - ax + ay) * inv_rr, ge_min)
                    g2 = ge_gain((hz - ax - ay) * inv_rr, ge_min)
                    g3 = ge_gain((hz + ax - ay) * inv_rr, ge_min)
                ax_ = ay_ = az_ = 0.0
                if use_drag:
                    wx, wy, wz = lin
                    if use_wind:
                        gusts()
                        gx, gy, gz = gust
                        wx, wy, wz = wx - wm0 - gx, wy - wm1 - gy, wz - wm2 - gz
                    r00, r01, r02 = 1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)
                    r10, r11, r12 = 2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)
                    vb = (r00 * wx + r10 * wy + r20 * wz, r01 * wx + r11 * wy + r21 * wz,
                          r02 * wx + r12 * wy + r22 * wz)  # R^T v_air
                    ax_, ay_, az_ = body_drag(vb, drag_lin, drag_quad)
                dwg = dw_geom(q[0], q[1], l1, l2) if use_dw else None
                cache = self._aero = (g0, g1, g2, g3, ax_, ay_, az_, -jdamp * qd[0], -jdamp * qd[1], dwg)
            g0, g1, g2, g3, fx, fy, dz, dj1, dj2, dwg = cache
            fc = self._fc
            f0 = f[0] + (fc[0] - f[0]) * lag
            f1 = f[1] + (fc[1] - f[1]) * lag
            f2 = f[2] + (fc[2] - f[2]) * lag
            f3 = f[3] + (fc[3] - f[3]) * lag
            f[0], f[1], f[2], f[3] = f0, f1, f2, f3
            f0, f1, f2, f3 = f0 * g0, f1 * g1, f2 * g2, f3 * g3
            self._thrusts = (f0, f1, f2, f3)
            fz = f0 + f1 + f2 + f3 + dz
            mx = d * (f0 + f1 - f2 - f3)
            my = d * (-f0 + f1 + f2 - f3)
            mz = kap * (-f0 + f1 - f2 + f3)
            tj1 = self._tj[0] + dj1
            tj2 = self._tj[1] + dj2
            if dwg is not None:
                # downwash is linear in the front-pair and back-pair thrust: geometry held, thrust current
                tf, tb = f0 + f3, f1 + f2
                fz += tf * dwg[0] + tb * dwg[4]
                my += tf * dwg[1] + tb * dwg[5]
                tj1 += tf * dwg[2] + tb * dwg[6]
                tj2 += tf * dwg[3] + tb * dwg[7]
            apply_force(r, -1, (fx, fy, fz), zero3, link_frame, physicsClientId=c)
            apply_torque(r, -1, (mx, my, mz), link_frame, physicsClientId=c)
            set_motors(r, joints, torque_mode, forces=(tj1, tj2), physicsClientId=c)
            step_sim(physicsClientId=c)
            raw = self._raw = None
            self._steps += 1
        self.time = self._steps * self.dt

    # ------------------------------------------------------------------ state
    @staticmethod
    def _W(roll, pitch):
        sr, cr, sp, cp = math.sin(roll), math.cos(roll), math.sin(pitch), math.cos(pitch)
        return np.array([[1.0, 0.0, -sp], [0.0, cr, sr * cp], [0.0, -sr, cr * cp]])

    @staticmethod
    def _state_from_raw(raw):
        pos, orn, lin, ang, q, qd = raw
        roll, pitch, yaw = _euler(orn)
        R = _rot(orn)
        wb = [R[0][i] * ang[0] + R[1][i] * ang[1] + R[2][i] * ang[2] for i in range(3)]  # R^T omega_world
        sr, cr = math.sin(roll), math.cos(roll)
        cp = math.cos(pitch)
        cp = math.copysign(max(abs(cp), 1e-6), cp)
        tp = math.sin(pitch) / cp
        # eta_dot = W^-1 omega_body (Z-Y-X)
        rd = wb[0] + sr * tp * wb[1] + cr * tp * wb[2]
        pd = cr * wb[1] - sr * wb[2]
        yd = (sr * wb[1] + cr * wb[2]) / cp
        chi = np.array([pos[0], pos[1], pos[2], roll, pitch, yaw, q[0], q[1]])
        chi_dot = np.array([lin[0], lin[1], lin[2], rd, pd, yd, qd[0], qd[1]])
        return chi, chi_dot

    def true_state(self):
        raw = self._raw if self._raw is not None else self._read()
        return self._state_from_raw(raw)

    def measure(self):
        chi, chi_dot = self.true_state()
        if self.params.effects.sensor_noise:
            n = self._noise_std * self._rng_sensor.standard_normal(16)
            chi += n[:8]
            chi_dot += n[8:]
            chi[5] = (chi[5] + math.pi) % (2 * math.pi) - math.pi
        return chi, chi_dot

    def true_accel(self):
        """Mean chi_ddot over the last step() call (its n_substeps physics steps, one held command).

        For step(1) this is Bullet's exact acceleration of that step (semi-implicit velocity update); for
        step(physics_hz / log_hz) it equals the backward difference of the true chi_dot at the log rate."""
        if self._accel_ref is None:
            return np.zeros(8)
        raw0, steps0 = self._accel_ref
        _, cd0 = self._state_from_raw(raw0)
        _, cd1 = self.true_state()
        return (cd1 - cd0) / ((self._steps - steps0) * self.dt)

    # ------------------------------------------------------------------ payload
    def attach_payload(self, mass_kg: float) -> None:
        m = float(mass_kg)
        mmax = self.params.payload.max_mass
        if not (math.isfinite(m) and 0.0 <= m <= mmax):
            raise ValueError(f"payload mass must be in [0, {mmax}] kg, got {mass_kg!r}")
        if self.payload_attached:
            raise ValueError("a payload is already attached; call release_payload() first")
        self.payload_attached = True
        self.payload_mass = m
        if m == 0.0:
            return
        c, r = self.client, self.robot
        g_half = 0.5 * self.params.arm.gripper_length
        ls = pb.getLinkState(r, GRIPPER, computeLinkVelocity=1, computeForwardKinematics=1, physicsClientId=c)
        com, orn, vel, omg = ls[0], ls[1], ls[6], ls[7]
        R = _rot(orn)
        off = (-R[0][2] * g_half, -R[1][2] * g_half, -R[2][2] * g_half)  # gripper COM -> grasp point
        pos = [com[i] + off[i] for i in range(3)]
        vp = np.array(vel) + np.cross(omg, off)
        self._payload_body = b = pb.createMultiBody(
            m, self._payload_shape, basePosition=pos, baseOrientation=orn, physicsClientId=c
        )
        pb.changeDynamics(b, -1, linearDamping=0.0, angularDamping=0.0, physicsClientId=c)
        pb.resetBaseVelocity(b, vp.tolist(), list(omg), physicsClientId=c)
        for link in (-1, JOINT1, JOINT2, GRIPPER):
            pb.setCollisionFilterPair(r, b, link, -1, 0, physicsClientId=c)
        self._payload_cid = pb.createConstraint(
            r, GRIPPER, b, -1, pb.JOINT_FIXED, [0, 0, 0], [0, 0, -g_half], [0, 0, 0], physicsClientId=c
        )
        pb.changeConstraint(self._payload_cid, maxForce=1e5, physicsClientId=c)
        self._raw = None

    def release_payload(self) -> None:
        """Open the gripper: the payload leaves the simulation (removed so it costs no physics time)."""
        if self._payload_cid is not None:
            pb.removeConstraint(self._payload_cid, physicsClientId=self.client)
            pb.removeBody(self._payload_body, physicsClientId=self.client)
        self._payload_cid = self._payload_body = None
        self.payload_attached = False
        self.payload_mass = 0.0
        self._raw = None

    # ------------------------------------------------------------------ properties
    @property
    def total_mass(self) -> float:
        return self.params.nominal_total_mass + self.payload_mass

    @property
    def motor_thrusts(self) -> np.ndarray:
        """Thrust each rotor produced in the last physics step [N] (ground effect included)."""
        return np.array(self._thrusts)

    @property
    def max_total_thrust(self) -> float:
        return 4.0 * self._fmax

    def end_effector_position(self) -> np.ndarray:
        pos, orn, _, _, q, _ = self._raw if self._raw is not None else self._read()
        a = self.params.arm
        pb_ = end_effector_body(q[0], q[1], a.mount_offset, a.link_lengths[0], a.link_lengths[1], a.gripper_length)
        R = _rot(orn)
        return np.array([pos[i] + R[i][0] * pb_[0] + R[i][1] * pb_[1] + R[i][2] * pb_[2] for i in range(3)])

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def _vec8(x, name):
        arr = np.array(x, dtype=float).reshape(-1)  # a copy: later changes to the caller's array do not leak in
        if arr.shape != (8,) or not math.isfinite(float(arr.sum())):
            raise ValueError(f"{name} must be 8 finite numbers (chi order), got shape {np.shape(x)}")
        return arr
