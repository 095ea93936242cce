"""Table II for the controller alone (ASMC, first-principles nominal H_hat): 4 cells x N trials, timed.

    python experiments/bench_closed_loop.py                       # defaults (conf/controller/asmc.yaml)
    python experiments/bench_closed_loop.py --robust paper --trials 10
    python experiments/bench_closed_loop.py --set controller.lam=[2,2,3.5,1.5,1.5,1.2,1,1] --set joint_hz=400
    python experiments/bench_closed_loop.py --set payloads_g=[0] --trials 2   # the mission without payload
The simulator is conf/sim/default.yaml (as the datasets), the controller conf/controller/asmc.yaml.
Prints a readable table and one JSON line per cell; writes outputs under --out.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import time
from pathlib import Path

import yaml

from aermani.eval.closed_loop import run_closed_loop
from aermani.eval.metrics import cell_name

ROOT = Path(__file__).resolve().parents[1]
PAPER_ASMC = {"p300_v0.5": 0.138, "p300_v1.0": 0.194, "p500_v0.5": 0.216, "p500_v1.0": 0.299}


def _load(name):
    return yaml.safe_load((ROOT / "conf" / name).read_text()) or {}


def _set(cfg: dict, spec: str):
    key, val = spec.split("=", 1)
    node, *path = key.split(".")
    tgt = cfg
    for k in [node, *path][:-1]:
        tgt = tgt.setdefault(k, {})
    tgt[[node, *path][-1]] = yaml.safe_load(val)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--robust", default=None, help="paper | per_row | scaled (default: the config's)")
    ap.add_argument("--ckpt", default=None, help="residual-model checkpoint flown as the predictor (default: none)")
    ap.add_argument("--set", action="append", default=[], help="override, e.g. controller.nu=1.0")
    ap.add_argument("--out", default=str(ROOT / "experiments" / "results" / "bench_closed_loop"))
    a = ap.parse_args()
    cfg = _load("eval/closed_loop.yaml")
    cfg["controller"] = _load("controller/asmc.yaml")
    cfg["mission"] = _load("mission/pick_place.yaml")
    cfg["sim"] = _load("sim/default.yaml")  # the simulator the data are generated with, not dataclass defaults
    cfg.update(trials=a.trials, workers=a.workers)
    if a.robust:
        cfg["controller"]["robust"] = a.robust
    for s in a.set:
        _set(cfg, s)
    t0 = time.perf_counter()
    m = run_closed_loop(cfg, predictor=a.ckpt, out_dir=a.out)
    wall = time.perf_counter() - t0
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    print(f"\n{'ASMC + ' + a.ckpt if a.ckpt else 'ASMC alone'}, robust={cfg['controller'].get('robust')}, {a.trials} trials/cell, {a.workers} workers, "
          f"wall {wall:.1f} s, commit {commit}")
    print(f"{'cell':<11} {'RMSE [m]':>16} {'paper':>6} {'max err':>8} {'att':>6} {'joint':>6} {'fail':>5}")
    for p in cfg["payloads_g"]:
        for v in cfg["speeds"]:
            c = cell_name(p, v)
            k = f"closed_loop/{c}"
            print(f"{c:<11} {m[k + '/rmse_mean']:>8.3f} ± {m[k + '/rmse_std']:.3f} {PAPER_ASMC.get(c, float('nan')):>6.3f} "
                  f"{m[k + '/max_err_mean']:>8.3f} {m[k + '/att_rmse_mean']:>6.3f} {m[k + '/joint_rmse_mean']:>6.3f} "
                  f"{m[k + '/failures']:>5d}")
    for p in cfg["payloads_g"]:
        for v in cfg["speeds"]:
            c = cell_name(p, v)
            row = {k.split("/")[-1]: val for k, val in m.items() if k.startswith(f"closed_loop/{c}/")}
            print(json.dumps({"cell": c, "robust": cfg["controller"].get("robust"), "paper_asmc": PAPER_ASMC.get(c),
                              "wall_s": round(wall, 1), "commit": commit, **row}))


if __name__ == "__main__":
    main()
