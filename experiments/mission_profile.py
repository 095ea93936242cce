"""Peak horizontal acceleration and speed of the pick-and-place reference per speed-ramp fraction.

    python experiments/mission_profile.py [--speeds 0.5 1.0]

Why mission.ramp_fraction is 0.2: it minimizes the peak acceleration at a given average speed. Longer ramps
raise the cruise speed (average / (1 - ramp)) through the lemniscate's lobe bends (curvature 4/|A| = 2.8 /m),
shorter ones the ramp acceleration itself. The tilt column is atan(a / g), to compare with the controller's
max_tilt_deg (35): the closed-loop evaluator refuses a reference beyond it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import yaml

from aermani.control.mission import PickPlaceMission
from aermani.sim.params import SimParams

ROOT = Path(__file__).resolve().parents[1]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--speeds", type=float, nargs="+", default=[0.5, 1.0])
    ap.add_argument("--ramps", type=float, nargs="+", default=[0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5])
    a = ap.parse_args()
    base = yaml.safe_load((ROOT / "conf" / "mission" / "pick_place.yaml").read_text())
    sim = SimParams()
    print(f"{'ramp':>5} {'speed':>6} {'peak |a_xy| m/s^2':>18} {'phase':>7} {'tilt deg':>9} {'peak |v| m/s':>13}")
    for rf in a.ramps:
        for v in a.speeds:
            m = PickPlaceMission({**base, "speed": v, "ramp_fraction": rf, "start_z": sim.vehicle.gear_height})
            acc, t, vmax = m.horizontal_peaks()
            tilt = np.degrees(np.arctan(acc / sim.gravity))
            print(f"{rf:>5.2f} {v:>6.2f} {acc:>18.2f} {m.phase(t):>7} {tilt:>9.1f} {vmax:>13.2f}")


if __name__ == "__main__":
    main()
