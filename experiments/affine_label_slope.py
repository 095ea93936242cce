"""Which slope in tau_t the training labels hold (issue 24, route 1's diagnosis).

    python -m experiments.affine_label_slope outputs/datasets/<key>/train.npz

The control-affine ridge on the current frame (chi_t, chi_dot_t, tau_(t-1)) and the logged command tau_t, fitted in
closed form (float64, no ridge penalty) on every sample of the training flights whose neighbours lie in its segment,
for three labels of the same flights: H (what every model trains on: tau - Mbar chi_ddot with chi_ddot the
Savitzky-Golay derivative of the logged chi_dot, data.derivative), H_true (the simulator's chi_ddot at the logging
instant) and H_fwd = tau_t - Mbar (chi_dot_true_(t+1) - chi_dot_true_t) / dt, the acceleration over the interval the
command tau_t is held. Prints the diagonal of the fitted slope C (to set beside the rigid-body I - Mbar M^-1 of
experiments/results/feedback_path.md). Nothing here is tuned.
"""

from __future__ import annotations

import sys

import numpy as np

from aermani.vehicle import arm_vehicle

MBAR = arm_vehicle().mbar_array
ROWS = ("x", "y", "z", "roll", "pitch", "yaw", "a1", "a2")


def affine_slope(x: np.ndarray, tau: np.ndarray, H: np.ndarray) -> np.ndarray:
    """C (D, D) of the least-squares H = W x + C tau + b."""
    z = np.concatenate([x, tau, np.ones((len(x), 1))], 1)
    coef = np.linalg.lstsq(z, H, rcond=None)[0]
    return coef[x.shape[1]:x.shape[1] + tau.shape[1]].T


def main(argv=None) -> None:
    path = (argv or sys.argv[1:])[0]
    d = np.load(path)
    seg, dt = d["segment"], float(np.median(np.diff(d["t"])))
    t = np.arange(1, len(seg) - 1)
    t = t[(seg[t - 1] == seg[t]) & (seg[t + 1] == seg[t])]  # tau_(t-1) and chi_dot_(t+1) in the segment
    x = np.concatenate([d["chi"][t], d["chi_dot"][t], d["tau"][t - 1]], 1)
    fwd = d["tau"][t] - MBAR * (d["chi_dot_true"][t + 1] - d["chi_dot_true"][t]) / dt
    labels = {"H (savgol, trained on)": d["H"][t], "H_true (sim chi_ddot)": d["H_true"][t],
              "H_fwd (held interval)": fwd}
    print(f"slope C of H = W x + C tau_t + b, diagonal; {len(t)} samples of {path}")
    print(f"{'label':<24} " + " ".join(f"{r:>7}" for r in ROWS))
    for name, H in labels.items():
        print(f"{name:<24} " + " ".join(f"{v:>7.3f}" for v in np.diag(affine_slope(x, d["tau"][t], H))))


if __name__ == "__main__":
    main()
