"""The paper's pick-and-place mission ("Experimental Scenario") as a smooth reference chi_d(t), over a family of paths.

Path (``mission.path``; PATHS): a closed curve through the tips A = point_A and B = -A at the altitude, its long axis
on A's direction, parametrised by th: th = 0 is A, th = -pi is B, th = pi/2 is where the vehicle takes off and lands.
  lemniscate     : the paper's Gerono figure-eight in the horizontal plane, crossing at the origin:
                   u = a cos th, w = a sin th cos th along (A/|A|, its horizontal normal), a = |A|.
  vertical_eight : the same figure-eight in the vertical plane through A and B (lobes climb and dive by a/2).
  circle         : the horizontal circle of radius |A| through A and B (start a quarter turn from A).
Phases (PHASES):
  ground   : rest below the start point, arm tucked (fills the predictor's history buffer before lift-off)
  takeoff  : straight up to the start point (quintic)
  to_A     : th pi/2 -> 0
  grasp    : hover at A, arm tucked -> grasp pose, payload attaches (event), arm -> release pose
  carry    : th 0 -> -pi, carrying the payload
  release  : hover at B, payload detaches (event; with ``release_at`` < 1 it detached in motion during the carry,
             at that fraction of the carry's arc length), arm -> tucked
  return   : th -pi -> -3pi/2 (back to the start point)
  land     : straight down to the start height, then rest
Each path segment runs at the requested average speed along its arc: the arc-length profile rises with a
quintic velocity ramp, cruises, and falls with the mirrored ramp, so position, velocity, acceleration and
jerk are continuous (chi_d is C2 with a continuous third derivative) and the vehicle is at rest at A and B.
Arm moves and takeoff/landing are quintic blends. Roll/pitch references are zero (the controller derives
the tilt from the force); yaw is held at ``yaw_deg``. A new mission kind is a class with PickPlaceMission's
interface registered in MISSIONS (``mission.name``); a new path family is a _Curve registered in PATHS.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from aermani.conventions import dataclass_from_dict
from aermani.vehicle import arm_vehicle

# This module serves the simulated arm only (it flies that vehicle): its widths and Mbar are that vehicle's.
CHI_DIM = arm_vehicle().chi_dim

DEG = np.pi / 180.0
PHASES = ("ground", "takeoff", "to_A", "grasp", "carry", "release", "return", "land")
FLIGHT_PHASES = ("to_A", "grasp", "carry", "release", "return")  # ground contact here is a failure


def _quintic(tau):
    """Smooth step P(tau) on [0, 1] with derivatives dP, ddP (per unit tau)."""
    t = np.clip(tau, 0.0, 1.0)
    return (10 * t**3 - 15 * t**4 + 6 * t**5, 30 * t**2 - 60 * t**3 + 30 * t**4, 60 * t - 180 * t**2 + 120 * t**3)


def _blend(t, T, start, end):
    """Quintic blend between two vectors over [0, T]: value, rate, acceleration."""
    P, dP, ddP = _quintic(t / T)
    d = np.asarray(end, float) - np.asarray(start, float)
    return start + P * d, dP / T * d, ddP / T**2 * d


class _ArcProfile:
    """Arc length s(t) over [0, T] for a segment of length L: quintic velocity ramps of Tr each end."""

    def __init__(self, length: float, duration: float, ramp_fraction: float):
        self.L, self.T = float(length), float(duration)
        self.Tr = ramp_fraction * self.T
        self.vc = self.L / (self.T - self.Tr)

    def __call__(self, t: float):
        T, Tr, vc = self.T, self.Tr, self.vc
        t = min(max(t, 0.0), T)
        if t < Tr:
            x = t / Tr
            P, dP, _ = _quintic(x)
            return vc * Tr * (2.5 * x**4 - 3 * x**5 + x**6), vc * P, vc * dP / Tr
        if t > T - Tr:
            x = (T - t) / Tr
            P, dP, _ = _quintic(x)
            return self.L - vc * Tr * (2.5 * x**4 - 3 * x**5 + x**6), vc * P, -vc * dP / Tr
        return vc * Tr * 0.5 + vc * (t - Tr), vc, 0.0


class _Curve:
    """A closed path through A (th = 0), the mirror point B = -A (th = -pi) and its start/end point (th = pi/2),
    centred at (0, 0, altitude). A family gives its two in-plane coordinates u(th), w(th) (with th-derivatives)
    along the long axis ex = A/|A| and its second plane axis (``vertical``: world z, else ey = ez x ex)."""

    vertical = False

    def __init__(self, tip_xy, altitude: float):
        tip = np.asarray(tip_xy, float)
        self.a = float(np.linalg.norm(tip))
        if self.a <= 0:
            raise ValueError(f"mission.point_A must differ from the origin, got {tip_xy}")
        ex = tip / self.a
        self.ex = np.array([ex[0], ex[1], 0.0])
        self.ey = np.array([0.0, 0.0, 1.0]) if self.vertical else np.array([-ex[1], ex[0], 0.0])
        self.centre = np.array([0.0, 0.0, float(altitude)])

    def _shape(self, th):
        raise NotImplementedError

    def derivs(self, th):
        """Position (3,) and its first two derivatives with respect to th (th may be an (n, 1) array)."""
        (u, du, ddu), (w, dw, ddw) = self._shape(th)
        m = lambda x, y: x * self.ex + y * self.ey  # noqa: E731
        return self.centre + m(u, w), m(du, dw), m(ddu, ddw)


class Lemniscate(_Curve):
    """Gerono figure-eight in the horizontal plane: u = a cos th, w = a sin th cos th (crossing at th = pi/2)."""

    def _shape(self, th):
        a = self.a
        return ((a * np.cos(th), -a * np.sin(th), -a * np.cos(th)),
                (0.5 * a * np.sin(2 * th), a * np.cos(2 * th), -2 * a * np.sin(2 * th)))


class VerticalEight(Lemniscate):
    """The same figure-eight in the vertical plane through A and B: the lobes climb and dive by a/2."""

    vertical = True


class Circle(_Curve):
    """Horizontal circle of radius |A| through A and B; it starts and ends at th = pi/2, a quarter turn from A."""

    def _shape(self, th):
        a = self.a
        return (a * np.cos(th), -a * np.sin(th), -a * np.cos(th)), (a * np.sin(th), a * np.cos(th), -a * np.sin(th))


PATHS = {"lemniscate": Lemniscate, "vertical_eight": VerticalEight, "circle": Circle}


class PathSegment:
    """th from th0 to th1 along a path family's curve, arc-length timed."""

    def __init__(self, curve: _Curve, th0: float, th1: float, speed: float, ramp_fraction: float):
        self.curve = curve
        ths = np.linspace(th0, th1, 4001)
        speeds = np.linalg.norm(curve.derivs(ths[:, None])[1], axis=-1)
        arc = np.concatenate([[0.0], np.cumsum(0.5 * (speeds[1:] + speeds[:-1]) * np.abs(np.diff(ths)))])
        self.ths, self.arc = ths, arc
        self.length = float(arc[-1])
        self.duration = self.length / speed
        self.sign = np.sign(th1 - th0)
        self.profile = _ArcProfile(self.length, self.duration, ramp_fraction)

    def __call__(self, t: float):
        s, sd, sdd = self.profile(t)
        th = float(np.interp(s, self.arc, self.ths))
        p, dp, ddp = self.curve.derivs(th)
        n = np.linalg.norm(dp)
        thd = self.sign * sd / n
        # s_dot = |p'| |th_dot|  ->  th_ddot from differentiating it once more.
        thdd = self.sign * sdd / n - (dp @ ddp) / n**2 * thd**2
        return p, dp * thd, ddp * thd**2 + dp * thdd

    def time_at(self, fraction: float) -> float:
        """Time at which the segment has covered ``fraction`` of its arc length (s(t) rises monotonically)."""
        ts = np.linspace(0.0, self.duration, 4001)
        s = np.array([self.profile(t)[0] for t in ts])
        return float(np.interp(fraction * self.length, s, ts))


@dataclass
class MissionConfig:
    """The mission group's schema (conf/mission): the paper's pick-and-place scenario by default."""

    name: str = "pick_place"  # the mission kind (MISSIONS)
    path: str = "lemniscate"  # lemniscate (the paper) | vertical_eight | circle (PATHS)
    speed: float = 0.5  # average speed along each path segment [m/s]; the closed-loop cells override it
    altitude: float = 1.5
    point_A: list = field(default_factory=lambda: [1.0, 1.0])  # B is the mirror image (-x, -y)
    start_z: float | None = None  # base height at rest; None: the closed-loop runner sets the sim's rest height
    yaw_deg: float = 0.0
    arm_tucked_deg: list = field(default_factory=lambda: [0.0, 90.0])
    arm_grasp_deg: list = field(default_factory=lambda: [50.0, 50.0])
    arm_release_deg: list = field(default_factory=lambda: [-50.0, -50.0])
    ground_s: float = 1.0  # on the ground first: the predictor's buffer fills before lift-off
    takeoff_speed: float = 0.5  # average vertical speed of takeoff and landing [m/s]
    arm_move_s: float = 2.0
    dwell_s: float = 1.0  # hover before and after each grasp/release event
    # Fraction of each path segment spent in each speed ramp. 0.2 minimizes the peak horizontal acceleration of
    # the lemniscate at a given average speed (longer ramps raise the cruise speed through the lobe bends, shorter
    # ones the ramp acceleration, and above the controller's tilt limit the vehicle fails;
    # experiments/mission_profile.py computes the profile).
    ramp_fraction: float = 0.2
    end_rest_s: float = 1.0
    return_and_land: bool = True
    # Where the payload detaches: this fraction of the carry path's arc length from A. 1.0: at B during the hover
    # (the paper); below 1 the vehicle releases it in motion and flies on to B.
    release_at: float = 1.0
    # short missions for tests: only the phases up to and including this one
    truncate_after: str | None = None

    def __post_init__(self):
        if self.path not in PATHS:
            raise ValueError(f"mission.path={self.path!r}; allowed: {tuple(PATHS)}")
        if self.name not in MISSIONS:
            raise ValueError(f"mission.name={self.name!r}; allowed: {tuple(MISSIONS)}")
        if not 0 < float(self.release_at) <= 1:
            raise ValueError(f"mission.release_at must be a fraction of the carry path in (0, 1], "
                             f"got {self.release_at}")
        for k in ("speed", "altitude", "takeoff_speed", "arm_move_s", "ground_s", "dwell_s"):
            if not float(getattr(self, k)) > 0:
                raise ValueError(f"mission.{k} must be > 0, got {getattr(self, k)}")
        if not 0 < self.ramp_fraction <= 0.5:
            raise ValueError(f"mission.ramp_fraction must be in (0, 0.5], got {self.ramp_fraction}")
        if self.truncate_after is not None and self.truncate_after not in PHASES:
            raise ValueError(f"mission.truncate_after={self.truncate_after!r}; allowed: {PHASES}")
        if self.start_z is None:
            self.start_z = 0.0
        if self.altitude <= self.start_z:
            raise ValueError(f"mission.altitude={self.altitude} must exceed start_z={self.start_z}")

    @classmethod
    def from_dict(cls, d: dict | None) -> "MissionConfig":
        return dataclass_from_dict(cls, d, "mission")

    def to_dict(self) -> dict:
        return asdict(self)


class PickPlaceMission:
    """``mission.reference(t) -> (chi_d, chi_dot_d, chi_ddot_d)``; ``phase(t)``; ``events``; ``duration``."""

    def __init__(self, config: MissionConfig | dict | None = None):
        c = config if isinstance(config, MissionConfig) else MissionConfig.from_dict(config)
        self.cfg = c
        self.curve = PATHS[c.path](c.point_A, c.altitude)
        self.point_A = self.curve.derivs(0.0)[0]
        self.point_B = self.curve.derivs(-np.pi)[0]
        tuck, grasp, rel = (np.asarray(x, float) * DEG for x in (c.arm_tucked_deg, c.arm_grasp_deg, c.arm_release_deg))
        self.arm_tucked = tuck
        T_z = (c.altitude - c.start_z) / c.takeoff_speed
        seg = lambda a, b: PathSegment(self.curve, a, b, c.speed, c.ramp_fraction)  # noqa: E731
        origin_air = self.curve.derivs(np.pi / 2)[0]  # where the path starts and ends
        ground = np.array([origin_air[0], origin_air[1], c.start_z])
        d, m = c.dwell_s, c.arm_move_s
        carry = seg(0.0, -np.pi)
        # (phase, duration, kind, data); kinds: hold, vertical, path, arm
        plan = [
            ("ground", c.ground_s, "hold", (ground, tuck)),
            ("takeoff", T_z, "vertical", (ground, origin_air, tuck)),
            ("to_A", None, "path", (seg(np.pi / 2, 0.0), tuck)),
            ("grasp", 2 * m + 2 * d, "arm2", (self.point_A, tuck, grasp, rel, m, d)),
            ("carry", None, "path", (carry, rel)),
            ("release", m + 2 * d, "arm1", (self.point_B, rel, tuck, m, d)),
            ("return", None, "path", (seg(-np.pi, -1.5 * np.pi), tuck)),
            ("land", T_z + c.end_rest_s, "vertical", (origin_air, ground, tuck)),
        ]
        if not c.return_and_land:
            plan = plan[:6]
        if c.truncate_after is not None:
            plan = plan[: [p[0] for p in plan].index(c.truncate_after) + 1]
        self.segments, t = [], 0.0
        for name, dur, kind, data in plan:
            dur = data[0].duration if kind == "path" else dur
            self.segments.append((name, t, dur, kind, data))
            t += dur
        self.duration = t
        start = {n: t0 for n, t0, *_ in self.segments}
        self.events = []
        if "grasp" in start:
            self.events.append((start["grasp"] + m + d, "grasp"))
        if c.release_at < 1 and "carry" in start:
            self.events.append((start["carry"] + carry.time_at(c.release_at), "release"))
        elif "release" in start:
            self.events.append((start["release"] + d, "release"))
        self.t_grasp = next((t for t, k in self.events if k == "grasp"), None)
        self.t_release = next((t for t, k in self.events if k == "release"), None)
        self._T_z = T_z
        self.liftoff_t = start.get("takeoff", 0.0)  # the scores start here
        self.takeoff_end = self.liftoff_t + T_z
        self.land_start = start.get("land", np.inf)

    def _segment(self, t: float):
        for seg in self.segments:
            if t < seg[1] + seg[2]:
                return seg
        return self.segments[-1]

    def phase(self, t: float) -> str:
        return self._segment(t)[0]

    def reference(self, t: float):
        name, t0, dur, kind, data = self._segment(float(t))
        tl = min(max(float(t) - t0, 0.0), dur)
        pos, vel, acc = np.zeros(3), np.zeros(3), np.zeros(3)
        arm, arm_d, arm_dd = np.zeros(2), np.zeros(2), np.zeros(2)
        if kind == "hold":
            pos, arm = data[0].copy(), data[1].copy()
        elif kind == "vertical":
            pos, vel, acc = _blend(min(tl, self._T_z), self._T_z, data[0], data[1])
            arm = data[2].copy()
        elif kind == "path":
            pos, vel, acc = data[0](tl)
            arm = data[1].copy()
        elif kind == "arm2":  # move to grasp, dwell (event mid-dwell), move to release pose, dwell
            point, a0, a1, a2, m, d = data
            pos = point.copy()
            if tl < m:
                arm, arm_d, arm_dd = _blend(tl, m, a0, a1)
            elif tl < m + d:
                arm = a1.copy()
            elif tl < 2 * m + d:
                arm, arm_d, arm_dd = _blend(tl - m - d, m, a1, a2)
            else:
                arm = a2.copy()
        elif kind == "arm1":  # dwell, event, dwell, move arm
            point, a0, a1, m, d = data
            pos = point.copy()
            if tl < 2 * d:
                arm = a0.copy()
            else:
                arm, arm_d, arm_dd = _blend(tl - 2 * d, m, a0, a1)
        chi_d, chi_dot_d, chi_ddot_d = np.zeros(CHI_DIM), np.zeros(CHI_DIM), np.zeros(CHI_DIM)
        chi_d[:3], chi_dot_d[:3], chi_ddot_d[:3] = pos, vel, acc
        chi_d[5] = self.cfg.yaw_deg * DEG
        chi_d[6:], chi_dot_d[6:], chi_ddot_d[6:] = arm, arm_d, arm_dd
        return chi_d, chi_dot_d, chi_ddot_d

    def start_state(self) -> np.ndarray:
        return self.reference(0.0)[0]

    def horizontal_peaks(self, dt: float = 0.005) -> tuple[float, float, float]:
        """(max |a_xy| [m/s^2], the time it occurs, max |v_xy| [m/s]) of the reference sampled every dt."""
        ts = np.arange(0.0, self.duration, dt)
        refs = [self.reference(t) for t in ts]
        a = np.array([np.linalg.norm(r[2][:2]) for r in refs])
        v = np.array([np.linalg.norm(r[1][:2]) for r in refs])
        return float(a.max()), float(ts[a.argmax()]), float(v.max())

    def required_tilt(self, gravity: float, dt: float = 0.005) -> tuple[float, float, float]:
        """(largest tilt [deg] the reference's acceleration needs, atan(|a_xy| / (g + a_z)), the time it occurs,
        |a_xy| [m/s^2] then). A reference that dives faster than free fall needs 180 deg."""
        ts = np.arange(0.0, self.duration, dt)
        acc = np.array([self.reference(t)[2][:3] for t in ts])
        a_xy = np.linalg.norm(acc[:, :2], axis=1)
        lift = gravity + acc[:, 2]
        tilt = np.where(lift > 0, np.degrees(np.arctan2(a_xy, np.maximum(lift, 1e-12))), 180.0)
        i = int(tilt.argmax())
        return float(tilt[i]), float(ts[i]), float(a_xy[i])

    def path_distance(self, pos: np.ndarray) -> float:
        """Distance from pos to the nearest point of the reference polyline (failure 'off the path')."""
        if not hasattr(self, "_poly"):
            ts = np.arange(0.0, self.duration, 0.05)
            self._poly = np.array([self.reference(t)[0][:3] for t in ts])
        return float(np.min(np.linalg.norm(self._poly - pos, axis=1)))


def make_mission(config: MissionConfig | dict | None = None):
    """The mission ``config.name`` names (a new mission is a class with PickPlaceMission's interface plus one line
    in MISSIONS)."""
    c = config if isinstance(config, MissionConfig) else MissionConfig.from_dict(config)
    return MISSIONS[c.name](c)


MISSIONS = {"pick_place": PickPlaceMission}
