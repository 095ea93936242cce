"""Peak horizontal acceleration, needed tilt and speed of the pick-and-place reference per path and ramp fraction.

    python -m experiments.mission_profile [--speeds 0.5 1.0] [--paths lemniscate circle vertical_eight]

Why mission.ramp_fraction is 0.2: it minimizes the peak acceleration at a given average speed. Longer ramps
raise the cruise speed (average / (1 - ramp)) through the lemniscate's lobe bends (curvature 4/|A| = 2.8 /m),
shorter ones the ramp acceleration itself. The tilt column is the largest atan(|a_xy| / (g + a_z)) along the
reference, to compare with the controller's max_tilt_deg (35): the closed-loop evaluator refuses a reference beyond
it (mission.required_tilt).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import yaml

from aermani.control.mission import PATHS, make_mission
from aermani.sim.params import SimParams

ROOT = Path(__file__).resolve().parents[1]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--speeds", type=float, nargs="+", default=[0.5, 1.0])
    ap.add_argument("--ramps", type=float, nargs="+", default=[0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5])
    ap.add_argument("--paths", nargs="+", default=["lemniscate"], choices=list(PATHS))
    a = ap.parse_args()
    base = yaml.safe_load((ROOT / "conf" / "mission" / "pick_place.yaml").read_text())
    sim = SimParams()
    print(f"{'path':>14} {'ramp':>5} {'speed':>6} {'peak |a_xy| m/s^2':>18} {'phase':>7} {'tilt deg':>9} "
          f"{'peak |v| m/s':>13}")
    for path in a.paths:
        for rf in a.ramps:
            for v in a.speeds:
                m = make_mission({**base, "path": path, "speed": v, "ramp_fraction": rf,
                                  "start_z": sim.vehicle.gear_height})
                acc, t, vmax = m.horizontal_peaks()
                tilt = m.required_tilt(sim.gravity)[0]
                print(f"{path:>14} {rf:>5.2f} {v:>6.2f} {acc:>18.2f} {m.phase(t):>7} {tilt:>9.1f} {vmax:>13.2f}")


if __name__ == "__main__":
    main()
