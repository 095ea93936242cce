"""How low a window model could score on the controller-shift flight, with and without the command it cannot see.

Fits a least-squares linear map from the whole window (every frame: chi, chi_dot, tau_{j-1}, and a constant) to
H_t on the shift flight itself, in sample: no model of that family can do better on that flight. Fitted twice: on
the window alone (what every model sees) and with tau_t appended (the command of the frame whose residual is
predicted, which the paper's formulation withholds). The gap between the two rows is the part of Table I's ctrl
shift column that no training data can remove. Scored like common_scale.py: RMSE per component over the reference
run's training-set H std, then the mean.

    python -m experiments.shift_floor --reference <pid run>/predictor [--history 10] [Hydra data overrides]
"""

from __future__ import annotations

import argparse

import numpy as np


def in_sample_rmse(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Per-column RMSE of the least-squares fit of y on [x, 1] (features standardized; a tiny ridge for rank)."""
    mu, sd = x.mean(0), x.std(0)
    z = np.hstack([(x - mu) / np.where(sd > 0, sd, 1.0), np.ones((len(x), 1))])
    w = np.linalg.solve(z.T @ z + 1e-6 * np.eye(z.shape[1]), z.T @ y)
    return np.sqrt(((z @ w - y) ** 2).mean(0))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--reference", required=True, help="a run's predictor: its training set's H std is the scale")
    ap.add_argument("--history", type=int, default=10, help="frames before the current one (the window's L)")
    ap.add_argument("overrides", nargs="*", help="data config overrides key=value (e.g. root=/tmp/datasets)")
    a = ap.parse_args(argv)
    from aermani.data import benchmark_flights
    from aermani.data.windows import gather_windows, window_starts
    from aermani.runtime.batch import BatchPredictor

    h_std = np.asarray(BatchPredictor(a.reference).h_std, dtype=float).reshape(-1)
    data = dict(o.split("=", 1) for o in a.overrides)
    shift = benchmark_flights.load_or_generate(data)["shift"]
    ends = window_starts(shift["segment"], a.history, 1)
    frames, H = gather_windows(shift, ends, a.history, 1)
    x, y = frames.reshape(len(frames), -1), H[:, 0]
    for name, feats in (("window (what the models see)", x),
                        ("window + tau_t (withheld)", np.hstack([x, shift["tau"][ends]]))):
        e = in_sample_rmse(feats, y) / h_std
        print(f"{name:<30} mean {e.mean():.3f}  per component {np.round(e, 2).tolist()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
