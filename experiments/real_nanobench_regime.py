"""How much of the thrust-axis residual is the battery regime: a label-only reading of the NanoBench flights.

    python -m experiments.real_nanobench_regime --data <release folder> [--split path]

Per flight that flies: the airborne mean battery voltage and the mean of H3 (the world z force residual, N). Prints
the least-squares line of mean H3 on voltage over the PID flights (slope, R^2), and, for the split's test flights,
H3's normalized RMSE (by the training flights' std of H3, as Table I normalizes) of three references that use the
labels themselves: predicting the training mean (what a model that knows nothing does on H3), the test flight's own
mean (the flight offset known exactly: the most a regime variable constant over a flight can give), and the
voltage line's value at the flight's voltage. No model is trained.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="path")
    a = ap.parse_args(argv)
    from aermani.data.nanobench import read_flights
    from aermani.data.nanobench_splits import check

    flights = read_flights(a.data, {"log_hz": 100, "derivative": {"method": "savgol", "window": 21, "order": 3}})
    split = check(a.split)
    pid = sorted(k for k, (_, info) in flights.items() if info["controller"] == "pid")
    v = np.array([flights[k][1]["vbat_mean"] for k in pid])
    h = np.array([flights[k][0]["H"][:, 2].mean() for k in pid])
    slope, icpt = np.polyfit(v, h, 1)
    r2 = 1 - np.sum((h - (slope * v + icpt)) ** 2) / np.sum((h - h.mean()) ** 2)
    within = np.mean([flights[k][0]["H"][:, 2].std() for k in pid])
    print(f"PID flights: {len(pid)}; mean H3 per flight {h.min():.3f}..{h.max():.3f} N (std {h.std():.4f} N across "
          f"flights, {within:.4f} N within one on average); mean H3 = {icpt:.3f} N {slope:+.4f} N/V x vbat: "
          f"R^2 = {r2:.2f}")
    train = [k for k in split["train"] if k in flights and k not in split["validation"]]
    test = [k for k in split["test"] if k in flights]
    h_tr = np.concatenate([flights[k][0]["H"][:, 2] for k in train])
    std = h_tr.std()
    refs = {"training mean": [], "flight's own mean": [], "voltage line": []}
    for k in test:
        y = flights[k][0]["H"][:, 2]
        vb = flights[k][1]["vbat_mean"]
        refs["training mean"].append((y - h_tr.mean()) ** 2)
        refs["flight's own mean"].append((y - y.mean()) ** 2)
        refs["voltage line"].append((y - (slope * vb + icpt)) ** 2)
    print(f"split {a.split}: {len(train)} training flights (std of H3 {std:.4f} N), {len(test)} test flights")
    for name, sq in refs.items():
        print(f"  H3 normalized RMSE, {name}: {np.sqrt(np.concatenate(sq).mean()) / std:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
