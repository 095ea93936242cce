"""The paper's pick-and-place mission ("Experimental Scenario") as a smooth reference chi_d(t).

Path: a figure-eight (lemniscate of Gerono) in the XY plane at z = altitude, its long axis on the diagonal,
its tips at A = (1, 1) and B = (-1, -1) and its crossing at the origin:
    u(th) = a cos th,  w(th) = a sin th cos th,   world xy = u (1,1)/sqrt2 + w (-1,1)/sqrt2,  a = |A|.
th = pi/2 is the origin, th = 0 is A, th = -pi is B. Phases:
  ground   : rest at the origin, arm tucked (fills the predictor's history buffer before lift-off)
  takeoff  : straight up to the altitude (quintic)
  to_A     : th pi/2 -> 0 (A's upper half-lobe)
  grasp    : hover at A, arm tucked -> grasp pose, payload attaches (event), arm -> release pose
  carry    : th 0 -> -pi (A's lower half-lobe, the crossing, B's upper half-lobe), carrying the payload
  release  : hover at B, payload detaches (event), arm -> tucked
  return   : th -pi -> -3pi/2 (B's lower half-lobe back to the origin)
  land     : straight down to the start height, then rest
Each path segment runs at the requested average speed along its arc: the arc-length profile rises with a
quintic velocity ramp, cruises, and falls with the mirrored ramp, so position, velocity, acceleration and
jerk are continuous (chi_d is C2 with a continuous third derivative) and the vehicle is at rest at A and B.
Arm moves and takeoff/landing are quintic blends. Roll/pitch references are zero (the controller derives
the tilt from the force); yaw is held at ``yaw_deg``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from aermani.conventions import CHI_DIM, dataclass_from_dict

DEG = np.pi / 180.0
PATHS = ("lemniscate",)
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


class Lemniscate:
    """Gerono figure-eight through A and -A, centred at the origin, at a fixed altitude."""

    def __init__(self, tip_xy, altitude: float):
        tip = np.asarray(tip_xy, float)
        self.a = float(np.linalg.norm(tip))
        if self.a <= 0:
            raise ValueError(f"mission.point_A must differ from the origin, got {tip_xy}")
        self.ex = tip / self.a  # long axis
        self.ey = np.array([-self.ex[1], self.ex[0]])
        self.z = float(altitude)

    def derivs(self, th):
        """xy position and its first two derivatives with respect to th."""
        a = self.a
        u, du, ddu = a * np.cos(th), -a * np.sin(th), -a * np.cos(th)
        w, dw, ddw = 0.5 * a * np.sin(2 * th), a * np.cos(2 * th), -2 * a * np.sin(2 * th)
        m = lambda x, y: x * self.ex + y * self.ey  # noqa: E731
        return m(u, w), m(du, dw), m(ddu, ddw)


class PathSegment:
    """th from th0 to th1 along the lemniscate, arc-length timed."""

    def __init__(self, curve: Lemniscate, th0: float, th1: float, speed: float, ramp_fraction: float):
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


@dataclass
class MissionConfig:
    name: str = "pick_place"
    path: str = "lemniscate"
    speed: float = 0.5  # average speed along each path segment [m/s]
    altitude: float = 1.5
    point_A: list = field(default_factory=lambda: [1.0, 1.0])
    start_z: float | None = None  # base height at rest; None: the closed-loop runner sets the sim's rest height
    yaw_deg: float = 0.0
    arm_tucked_deg: list = field(default_factory=lambda: [0.0, 90.0])
    arm_grasp_deg: list = field(default_factory=lambda: [50.0, 50.0])
    arm_release_deg: list = field(default_factory=lambda: [-50.0, -50.0])
    ground_s: float = 1.0
    takeoff_speed: float = 0.5  # average vertical speed of takeoff and landing [m/s]
    arm_move_s: float = 2.0
    dwell_s: float = 1.0  # hover before and after each grasp/release event
    # Fraction of each path segment spent in each speed ramp. 0.2 minimizes the peak horizontal acceleration of
    # the lemniscate at a given average speed (1.0 m/s: 0.4 -> 9.4 m/s^2, 0.2 -> 5.4 m/s^2; longer ramps raise the
    # cruise speed through the lobe bends, shorter ones the ramp acceleration; experiments/mission_profile.py).
    ramp_fraction: float = 0.2
    end_rest_s: float = 1.0
    return_and_land: bool = True
    # short missions for tests: only the phases up to and including this one
    truncate_after: str | None = None

    def __post_init__(self):
        if self.path not in PATHS:
            raise ValueError(f"mission.path={self.path!r}; allowed: {PATHS}")
        if self.name != "pick_place":
            raise ValueError(f"mission.name={self.name!r}; allowed: ('pick_place',)")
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
        self.curve = Lemniscate(c.point_A, c.altitude)
        self.point_A = np.array([*self.curve.derivs(0.0)[0], c.altitude])
        self.point_B = np.array([*self.curve.derivs(-np.pi)[0], c.altitude])
        tuck, grasp, rel = (np.asarray(x, float) * DEG for x in (c.arm_tucked_deg, c.arm_grasp_deg, c.arm_release_deg))
        self.arm_tucked = tuck
        T_z = (c.altitude - c.start_z) / c.takeoff_speed
        seg = lambda a, b: PathSegment(self.curve, a, b, c.speed, c.ramp_fraction)  # noqa: E731
        origin_air = np.array([0.0, 0.0, c.altitude])
        ground = np.array([0.0, 0.0, c.start_z])
        d, m = c.dwell_s, c.arm_move_s
        # (phase, duration, kind, data); kinds: hold, vertical, path, arm
        plan = [
            ("ground", c.ground_s, "hold", (ground, tuck)),
            ("takeoff", T_z, "vertical", (ground, origin_air, tuck)),
            ("to_A", None, "path", (seg(np.pi / 2, 0.0), tuck)),
            ("grasp", 2 * m + 2 * d, "arm2", (self.point_A, tuck, grasp, rel, m, d)),
            ("carry", None, "path", (seg(0.0, -np.pi), rel)),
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
        if "release" in start:
            self.events.append((start["release"] + d, "release"))
        self.t_grasp = next((t for t, k in self.events if k == "grasp"), None)
        self.t_release = next((t for t, k in self.events if k == "release"), None)
        self._T_z = T_z
        self.takeoff_end = start.get("takeoff", 0.0) + T_z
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
            xy, dxy, ddxy = data[0](tl)
            pos, vel, acc = np.array([*xy, self.cfg.altitude]), np.array([*dxy, 0.0]), np.array([*ddxy, 0.0])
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

    def path_distance(self, pos: np.ndarray) -> float:
        """Distance from pos to the nearest point of the reference polyline (failure 'off the path')."""
        if not hasattr(self, "_poly"):
            ts = np.arange(0.0, self.duration, 0.05)
            self._poly = np.array([self.reference(t)[0][:3] for t in ts])
        return float(np.min(np.linalg.norm(self._poly - pos, axis=1)))


def build_mission(config) -> PickPlaceMission:
    return PickPlaceMission(config)
