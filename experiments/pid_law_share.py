"""How much of a simulated training set's command is the data-collection PID law (data.collection, issue 24 route 2).

The nominal PID cascade is replayed on the logged measured states and references of every training sub-flight and
compared with the logged tau: R^2 = 1 - sum (tau - PID)^2 / sum (tau - mean tau)^2 per axis, and the RMS of
tau - PID. A paper-protocol set (collection pid) is the PID law exactly (R^2 = 1, RMS 0); under excite the
randomized gains, the ASMC-flown sub-flights and the input excitation are what is left. Needs log_hz = control_hz
(the replay must see every control step).

    python -m experiments.pid_law_share <dataset folder> [<dataset folder> ...]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

REFERENCE = ("chi", "chi_dot", "chi_d", "chi_dot_d", "chi_ddot_d")


def pid_law_residual(arrays: dict, flights: list[dict], dt: float = 0.01) -> np.ndarray:
    """tau minus the nominal PID replayed sub-flight by sub-flight (``flights``: the meta's training entries, in
    order, each with its ``samples``), (N, 8)."""
    from aermani.control.pid import PIDCascade

    out, i0 = [], 0
    for f in flights:
        pid, stop = PIDCascade(), i0 + int(f["samples"])
        law = [pid.command(*(arrays[k][i] for k in REFERENCE), dt) for i in range(i0, stop)]
        out.append(arrays["tau"][i0:stop] - np.array(law))
        i0 = stop
    return np.concatenate(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("datasets", nargs="+", type=Path, help="cached simulated dataset folders (meta.json, train.npz)")
    a = ap.parse_args(argv)
    from aermani.data.store import load_dataset

    for path in a.datasets:
        meta = json.loads((path / "meta.json").read_text())
        if float(meta["config"]["log_hz"]) != float(meta["config"]["control_hz"]):
            raise SystemExit(f"{path}: log_hz {meta['config']['log_hz']} != control_hz: the replay needs every step")
        tau = load_dataset(path).train
        flights = [f for f in meta["flights"] if f["split"] == "train"]
        res = pid_law_residual(tau, flights, 1.0 / float(meta["config"]["control_hz"]))
        modes = np.concatenate([[f.get("mode", "pid")] * int(f["samples"]) for f in flights])
        print(f"{path.name} ({meta['config'].get('collection', 'pid')}): R^2 of the nominal PID law per axis "
              "[x y z roll pitch yaw a1 a2]; RMS(tau - PID)")
        for mode in [*dict.fromkeys(modes), "all"]:
            m = np.ones(len(modes), bool) if mode == "all" else modes == mode
            t, r = tau["tau"][m], res[m]
            r2 = 1 - (r ** 2).sum(0) / ((t - t.mean(0)) ** 2).sum(0)
            print(f"  {mode:<20} R^2 {np.array2string(r2, precision=2, suppress_small=True)}  "
                  f"RMS {np.array2string(np.sqrt((r ** 2).mean(0)), precision=3, suppress_small=True)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
