"""Smooth reference trajectories chi_d(t) with analytic first and second derivatives.

Every trajectory is a callable ``traj(t) -> (chi_d, chi_dot_d, chi_ddot_d)`` (three (8,) arrays);
``traj.evaluate(ts)`` is the vectorized form ((n, 8) each) used to precompute a whole flight.
Roll and pitch references are zero: the PID cascade derives the desired tilt from the desired force,
so only x, y, z, yaw, alpha1, alpha2 are shaped here.

- ``RandomSinusoidTrajectory``: data collection. Each shaped coordinate is its centre plus a sum of
  sinusoids with seeded random amplitudes, frequencies and phases. The amplitudes sum to the
  half-range of the coordinate, so the reference never leaves its bounds; frequencies are chosen so
  the peak planar speed reaches ~1.5-2 m/s. A quintic smooth-step blends from the start pose
  (hover) into the motion, so the flight starts at rest and chi_d stays C-infinity afterwards.
- ``LemniscateTrajectory``: the deterministic validation path (a figure-eight in XY with a slow
  altitude wave, yaw sweep and arm motion), distinct from the training family.
- ``HoverTrajectory``: constant pose (tests, label checks).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from aermani.vehicle import arm_vehicle

# This module serves the simulated arm only (it flies that vehicle): its widths and Mbar are that vehicle's.
CHI_DIM = arm_vehicle().chi_dim

DEG = np.pi / 180.0

# Shaped coordinates: index into chi, default (low, high) range [m or rad].
DEFAULT_RANGES = {
    0: (-2.0, 2.0),  # x
    1: (-2.0, 2.0),  # y
    2: (0.8, 2.5),  # z
    5: (-90 * DEG, 90 * DEG),  # yaw
    6: (-60 * DEG, 60 * DEG),  # alpha1
    7: (-60 * DEG, 100 * DEG),  # alpha2
}
# Start pose: hover at 1 m, arm tucked (paper's take-off pose alpha = (0, 90 deg)).
HOVER_START = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 90 * DEG])


def smoothstep(t, T: float):
    """Quintic 0->1 step over [0, T] with zero first and second derivative at both ends.
    t: scalar or array; returns (e, de/dt, d2e/dt2) shaped like t."""
    t = np.asarray(t, dtype=np.float64)
    if T <= 0:
        return np.ones_like(t), np.zeros_like(t), np.zeros_like(t)
    s = np.clip(t / T, 0.0, 1.0)
    inside = (t > 0) & (t < T)
    e = 10 * s**3 - 15 * s**4 + 6 * s**5
    de = np.where(inside, (30 * s**2 - 60 * s**3 + 30 * s**4) / T, 0.0)
    dde = np.where(inside, (60 * s - 180 * s**2 + 120 * s**3) / T**2, 0.0)
    return e, de, dde


class Trajectory:
    """Base: subclasses implement the vectorized ``_shape(t (n,)) -> three (n, 8)``; ``evaluate``
    applies the start blend; ``__call__(t)`` is the scalar form."""

    start: np.ndarray = HOVER_START
    blend_s: float = 0.0

    def _shape(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        raise NotImplementedError

    def evaluate(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """chi_d, chi_dot_d, chi_ddot_d at the times t (n,), each (n, 8)."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        f, df, ddf = self._shape(t)
        e, de, dde = (x[:, None] for x in smoothstep(t, self.blend_s))
        h = self.start[None, :]
        # chi_d = h + e (f - h): product rule for the derivatives (identity once e == 1).
        return h + e * (f - h), de * (f - h) + e * df, dde * (f - h) + 2 * de * df + e * ddf

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a, b, c = self.evaluate(np.array([float(t)]))
        return a[0], b[0], c[0]


@dataclass
class HoverTrajectory(Trajectory):
    pose: np.ndarray = None

    def __post_init__(self):
        self.pose = HOVER_START.copy() if self.pose is None else np.asarray(self.pose, float)
        if self.pose.shape != (CHI_DIM,):
            raise ValueError(f"hover pose must have shape (8,), got {self.pose.shape}")
        self.start = self.pose

    def _shape(self, t):
        z = np.zeros((len(t), CHI_DIM))
        return np.broadcast_to(self.pose, z.shape).copy(), z, z.copy()


class RandomSinusoidTrajectory(Trajectory):
    """Seeded sum-of-sinusoids reference (see module docstring).

    n_terms   : sinusoids per coordinate
    freq_hz   : (low, high) frequency range for position terms; yaw/arm use ``angle_freq_hz``
    ranges    : {chi index: (low, high)} overrides of DEFAULT_RANGES
    blend_s   : duration of the start blend from ``start``
    min_speed_bound : x and y frequencies are raised until sum_k A_k w_k >= this [m/s]
    """

    def __init__(
        self,
        seed: int,
        n_terms: int = 3,
        freq_hz: tuple[float, float] = (0.03, 0.25),
        angle_freq_hz: tuple[float, float] = (0.03, 0.2),
        ranges: dict | None = None,
        blend_s: float = 4.0,
        start: np.ndarray | None = None,
        min_speed_bound: float = 1.8,
    ):
        if n_terms < 1:
            raise ValueError(f"n_terms must be >= 1, got {n_terms}")
        for name, (lo, hi) in (("freq_hz", freq_hz), ("angle_freq_hz", angle_freq_hz)):
            if not 0 < lo <= hi:
                raise ValueError(f"{name} must satisfy 0 < low <= high, got ({lo}, {hi})")
        rng = np.random.default_rng(seed)
        rngs = dict(DEFAULT_RANGES)
        for k, v in (ranges or {}).items():
            lo, hi = float(v[0]), float(v[1])
            if int(k) not in DEFAULT_RANGES or hi < lo:
                raise ValueError(f"bad trajectory range {k}: {v} (index in {sorted(DEFAULT_RANGES)}, low <= high)")
            rngs[int(k)] = (lo, hi)
        self.idx = np.array(sorted(rngs))
        lo = np.array([rngs[i][0] for i in self.idx])
        hi = np.array([rngs[i][1] for i in self.idx])
        self.centre = 0.5 * (lo + hi)
        half = 0.5 * (hi - lo)
        # Amplitude weights on the simplex: sum of |A_k| equals the half range -> bounded reference.
        w = rng.dirichlet(np.full(n_terms, 2.0), size=len(self.idx))
        self.amp = w * half[:, None]
        f_lo = np.where(self.idx < 3, freq_hz[0], angle_freq_hz[0])
        f_hi = np.where(self.idx < 3, freq_hz[1], angle_freq_hz[1])
        # Log-uniform frequencies: slow wide sweeps plus faster small excitations.
        u = rng.random((len(self.idx), n_terms))
        self.omega = 2 * np.pi * np.exp(np.log(f_lo)[:, None] + u * np.log(f_hi / f_lo)[:, None])
        # Speed up x/y whose attainable peak speed sum(A w) is below min_speed_bound, so every
        # flight reaches >= ~1.5 m/s somewhere (the bounds stay: only frequencies change).
        for r in np.flatnonzero(self.idx < 2):
            bound = float((self.amp[r] * self.omega[r]).sum())
            if 0 < bound < min_speed_bound:
                self.omega[r] *= min_speed_bound / bound
        self.phase = rng.uniform(0, 2 * np.pi, (len(self.idx), n_terms))
        self.blend_s = float(blend_s)
        self.start = HOVER_START.copy() if start is None else np.asarray(start, float)

    def _shape(self, t):
        arg = self.omega[None] * t[:, None, None] + self.phase[None]  # (n, coords, terms)
        s, c = np.sin(arg), np.cos(arg)
        f, df, ddf = (np.zeros((len(t), CHI_DIM)) for _ in range(3))
        f[:, self.idx] = self.centre + (self.amp * s).sum(-1)
        df[:, self.idx] = (self.amp * self.omega * c).sum(-1)
        ddf[:, self.idx] = -(self.amp * self.omega**2 * s).sum(-1)
        return f, df, ddf


class LemniscateTrajectory(Trajectory):
    """Figure-eight (Gerono lemniscate) x = a sin(w t), y = b sin(2 w t)/2 at z = z0 + dz sin(w_z t),
    yaw and both joints swept sinusoidally. Deterministic (no seed)."""

    def __init__(
        self,
        a: float = 1.5,
        b: float = 1.5,
        period_s: float = 12.0,
        z0: float = 1.5,
        dz: float = 0.3,
        z_period_s: float = 17.0,
        yaw_amp: float = 45 * DEG,
        alpha1_amp: float = 45 * DEG,
        alpha2_mid: float = 30 * DEG,
        alpha2_amp: float = 50 * DEG,
        arm_period_s: float = 9.0,
        blend_s: float = 4.0,
    ):
        if period_s <= 0 or z_period_s <= 0 or arm_period_s <= 0:
            raise ValueError("lemniscate periods must be positive")
        self.a, self.b, self.z0, self.dz = a, b, z0, dz
        self.w = 2 * np.pi / period_s
        self.wz = 2 * np.pi / z_period_s
        self.wa = 2 * np.pi / arm_period_s
        self.yaw_amp, self.a1, self.a2m, self.a2 = yaw_amp, alpha1_amp, alpha2_mid, alpha2_amp
        self.blend_s = float(blend_s)
        self.start = HOVER_START.copy()

    def _shape(self, t):
        w, wz, wa = self.w, self.wz, self.wa
        f, df, ddf = (np.zeros((len(t), CHI_DIM)) for _ in range(3))

        def sin_term(i, offset, amp, om, ph=0.0):
            f[:, i] = offset + amp * np.sin(om * t + ph)
            df[:, i] = amp * om * np.cos(om * t + ph)
            ddf[:, i] = -amp * om**2 * np.sin(om * t + ph)

        sin_term(0, 0.0, self.a, w)
        sin_term(1, 0.0, self.b / 2, 2 * w)
        sin_term(2, self.z0, self.dz, wz)
        sin_term(5, 0.0, self.yaw_amp, w / 2)
        sin_term(6, 0.0, self.a1, wa)
        sin_term(7, self.a2m, self.a2, wa * 0.7, ph=np.pi / 2)
        return f, df, ddf


def build_trajectory(kind: str, seed: int = 0, **kwargs) -> Trajectory:
    """Factory used by collection: kind in {random, lemniscate, hover}."""
    if kind == "random":
        return RandomSinusoidTrajectory(seed, **kwargs)
    if kind == "lemniscate":
        return LemniscateTrajectory(**kwargs)
    if kind == "hover":
        return HoverTrajectory(**kwargs)
    raise ValueError(f"unknown trajectory kind {kind!r}; allowed: random, lemniscate, hover")
