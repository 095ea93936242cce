"""Who supplies H_hat at each control step of a closed-loop trial, and the guards on a learned predictor.

H_hat handed to the controller = h_prior(chi, chi_ddot_d) + the predictor's estimate. ``h_prior``: "nominal" is the
first-principles gravity/inertia model (aermani.control.nominal), "none" is zero, "auto" is "nominal" for the
controller alone (no predictor: the paper's ASMC row) and "none" with a learned predictor, whose H holds gravity.

Before the hand-over: ``prefill: zero`` is Algorithm 1 (H_hat = 0 until the buffer holds L+1 frames);
``prefill: nominal`` lets H_nom stand in until the buffer is full AND the measured height is >= ``prefill_min_z``
(the floor of the training flights); the hand-over is latched. Why nominal: H_hat = 0 holds no gravity, so it cannot
hold the vehicle, and the frames it produces on the ground lie far outside the training set.

A control-affine predictor (``predictor.affine``, model.config.residual=affine) answers (a, B) of H_hat = a + B tau_t:
``h_hat`` then returns the intercept a (plus the prior) and ``slope`` holds B for the controller's solve
(control/affine_command.py); ``slope`` is None whenever H_hat is plain (the stand-in, a plain model).

After it: ``h_filter_hz`` low-passes the estimate at the control rate (first order; an affine one's a and B alike).
The estimate feeds the force, whose direction is the desired tilt, differentiated twice for the attitude rows, so
H_hat jitter becomes a saturating attitude command. The input guard ``predictor.clip_frames_std`` lives in
OnlinePredictor. What each choice measured: docs/decisions.md, "Handing a learned H_hat to the controller".

The predictor's frames (``FrameFeed``): tau_{j-1} is the command held at the frame (``frame_tau: last``) or the time
average of the commands applied over the last frame interval (``mean``; differs when inner loops run).
"""

from __future__ import annotations

import math

import numpy as np

from aermani.vehicle import arm_vehicle

# This module serves the simulated arm only (it flies that vehicle): its widths and Mbar are that vehicle's.
CHI_DIM = arm_vehicle().chi_dim

PRIORS = ("auto", "none", "nominal")
PREFILLS = ("zero", "nominal")
FRAME_TAUS = ("last", "mean")


class HandoverPolicy:
    """``h_hat(t, chi_m, chi_ddot_d)`` once per control step; ``t_handover`` and ``latency_ms`` afterwards."""

    def __init__(self, predictor, sim_params, h_prior: str = "auto", prefill: str = "nominal",
                 prefill_min_z: float = 0.8, h_filter_hz: float | None = 2.0, control_hz: float = 50.0):
        from aermani.control.nominal import NominalResidual

        self.predictor = predictor
        mode = h_prior if h_prior != "auto" else ("nominal" if predictor is None else "none")
        self.prior = NominalResidual(sim_params) if mode == "nominal" else None
        needs_stand_in = predictor is not None and prefill == "nominal" and self.prior is None
        self.stand_in = NominalResidual(sim_params) if needs_stand_in else None
        self.prefill_min_z = float(prefill_min_z)
        self.alpha = 1.0 if not h_filter_hz else 1.0 - math.exp(-2 * math.pi * float(h_filter_hz) / control_hz)
        self.learned = False
        self.t_handover: float | None = None
        self.h_learned = None  # the filtered estimate (an affine predictor's a and B, flattened)
        self.slope = None  # B of a control-affine H_hat at this control step, else None
        self.latency_ms: list = []

    @classmethod
    def from_config(cls, cfg, predictor, sim_params) -> "HandoverPolicy":
        return cls(predictor, sim_params, cfg.h_prior, cfg.prefill, cfg.prefill_min_z, cfg.h_filter_hz, cfg.control_hz)

    def h_hat(self, t: float, chi_m, chi_ddot_d) -> np.ndarray:
        h = np.zeros(CHI_DIM) if self.prior is None else self.prior(chi_m, chi_ddot_d)
        p = self.predictor
        if not self.learned and p is not None and p.ready:
            self.learned = self.stand_in is None or chi_m[2] >= self.prefill_min_z
            self.t_handover = t if self.learned else None
        if self.learned:
            affine = getattr(p, "affine", False)
            est = (np.concatenate([x.ravel() for x in p.estimate_affine()]) if affine
                   else np.asarray(p.estimate(), float))
            self.h_learned = est if self.h_learned is None else self.h_learned + self.alpha * (est - self.h_learned)
            self.latency_ms.append(1e3 * float(p.last_latency_s))
            if affine:
                self.slope = self.h_learned[CHI_DIM:].reshape(CHI_DIM, CHI_DIM)
                return h + self.h_learned[:CHI_DIM]
            return h + self.h_learned
        if self.stand_in is not None:
            return self.stand_in(chi_m, chi_ddot_d)  # the prior is zero here (h_prior none)
        return h


class FrameFeed:
    """Pushes one predictor frame per data tick with the command over the last frame interval."""

    def __init__(self, predictor, frame_tau: str = "last"):
        self.predictor, self.mean = predictor, frame_tau == "mean"
        self._sum, self._n = np.zeros(CHI_DIM), 0

    def applied(self, tau) -> None:
        """The command held over one physics step."""
        self._sum += tau
        self._n += 1

    def push(self, chi_m, chi_dot_m, tau) -> None:
        if self.predictor is None:
            return
        self.predictor.push(chi_m, chi_dot_m, self._sum / self._n if (self.mean and self._n) else tau)
        self._sum[:], self._n = 0.0, 0
