"""What a closed-loop trial keeps at each control step, and the scores computed from it.

Scores use the true state at the control steps from lift-off to the end: position RMSE [m] (RMS of |p - p_d|,
the paper's score), max position error, attitude RMSE (roll/pitch against the controller's desired tilt, yaw),
joint RMSE [rad], control effort (RMS force [N] and RMS of the torque rows [N m]).
"""

from __future__ import annotations

import numpy as np

from aermani.control.mission import PHASES

FIELDS = ("t", "chi", "chi_d", "tau", "h_hat", "phase")
SCORES = ("rmse", "max_err", "att_rmse", "joint_rmse", "effort_force", "effort_torque")


class TrialRecorder:
    def __init__(self):
        self._log = {k: [] for k in FIELDS}

    def __len__(self) -> int:
        return len(self._log["t"])

    def record(self, t: float, chi_true, chi_d, tau, h_hat, phase: str) -> None:
        """One control step: the true state, the controller's full reference (with its desired tilt), the command,
        the H_hat it used and the mission phase."""
        for k, v in zip(FIELDS[:-1], (t, chi_true, chi_d, tau, h_hat)):
            self._log[k].append(np.array(v, float) if k != "t" else float(t))
        self._log["phase"].append(PHASES.index(phase))

    def arrays(self) -> dict:
        return {k: np.asarray(v) for k, v in self._log.items()}

    def score(self, liftoff_t: float) -> dict:
        """The scores over the control steps at t >= liftoff_t (all steps if none is that late); NaN when empty."""
        nan = float("nan")
        if not len(self):
            return {**{k: nan for k in SCORES}, "n": 0}
        log = self.arrays()
        m = log["t"] >= liftoff_t
        if not m.any():
            m = np.ones_like(log["t"], bool)
        e = log["chi"][m] - log["chi_d"][m]
        e[:, 3:6] = (e[:, 3:6] + np.pi) % (2 * np.pi) - np.pi
        pe = np.linalg.norm(e[:, :3], axis=1)
        tau = log["tau"][m]
        rms = lambda x: float(np.sqrt(np.mean(np.sum(x**2, axis=1))))  # noqa: E731
        vals = dict(rmse=float(np.sqrt(np.mean(pe**2))), max_err=float(np.max(pe)), att_rmse=rms(e[:, 3:6]),
                    joint_rmse=rms(e[:, 6:]), effort_force=rms(tau[:, :3]), effort_torque=rms(tau[:, 3:]))
        return {**{k: (v if np.isfinite(v) else nan) for k, v in vals.items()}, "n": int(m.sum())}
