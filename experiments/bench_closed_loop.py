"""Table II for the controller alone (or one checkpoint): every cell x N trials, timed. Arguments after the options
are Hydra overrides of evaluate.py's config (conf/eval.yaml with eval=closed_loop), so every key is the one users set.

    python -m experiments.bench_closed_loop                                    # ASMC alone, conf/ as shipped
    python -m experiments.bench_closed_loop controller=asmc_integral eval.trials=3
    python -m experiments.bench_closed_loop eval.wind=null eval.trials=3       # trials without wind
    python -m experiments.bench_closed_loop mission=circle 'eval.speeds=[0.75]'
    python -m experiments.bench_closed_loop --ckpt outputs/.../predictor controller.rate_filter_hz=8
Prints a readable table (with the per-trial spread) and one JSON line per cell; writes outputs under --out.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import time
from pathlib import Path

from aermani.eval.closed_loop import run_closed_loop
from aermani.eval.metrics import cell_name

ROOT = Path(__file__).resolve().parents[1]
PAPER_ASMC = {"p300_v0.5": 0.138, "p300_v1.0": 0.194, "p500_v0.5": 0.216, "p500_v1.0": 0.299}


def compose_closed_loop(overrides: list[str]) -> dict:
    """ClosedLoopConfig fields exactly as `evaluate.py eval=closed_loop <overrides>` composes them."""
    from hydra import compose, initialize_config_dir

    from aermani.eval.evaluate import closed_loop_config

    with initialize_config_dir(str(ROOT / "conf"), version_base=None):
        return closed_loop_config(compose("eval", overrides=["eval=closed_loop", *overrides]))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ckpt", default=None, help="residual-model checkpoint flown as the predictor (default: none)")
    ap.add_argument("--out", default=str(ROOT / "experiments" / "results" / "bench_closed_loop"))
    ap.add_argument("overrides", nargs="*", help="Hydra overrides, e.g. eval.trials=3 controller=asmc_integral")
    a = ap.parse_args()
    cfg = compose_closed_loop(a.overrides)
    t0 = time.perf_counter()
    m = run_closed_loop(cfg, predictor=a.ckpt, out_dir=a.out)
    wall = time.perf_counter() - t0
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                            text=True).stdout.strip()
    ctl = cfg["controller"]
    print(f"\n{'ASMC + ' + a.ckpt if a.ckpt else 'ASMC alone'}, robust={ctl.get('robust')}, "
          f"integral={ctl.get('integral')}, {cfg['trials']} trials/cell, {cfg['workers']} workers, wind={cfg['wind']}, "
          f"mission={cfg['mission'].get('path')}, overrides {a.overrides}, wall {wall:.1f} s, commit {commit}")
    print(f"{'cell':<11} {'RMSE [m] mean ± trial std':>26} {'paper':>6} {'max err':>8} {'att':>6} {'joint':>6} "
          f"{'fail':>5}")
    cells = [cell_name(p, v) for p in cfg["payloads_g"] for v in cfg["speeds"]]
    for c in cells:
        k = f"closed_loop/{c}"
        print(f"{c:<11} {m[k + '/rmse_mean']:>16.3f} ± {m[k + '/rmse_std']:.3f} "
              f"{PAPER_ASMC.get(c, float('nan')):>6.3f} {m[k + '/max_err_mean']:>8.3f} {m[k + '/att_rmse_mean']:>6.3f} "
              f"{m[k + '/joint_rmse_mean']:>6.3f} {m[k + '/failures']:>5d}")
    for c in cells:
        row = {k.split("/")[-1]: val for k, val in m.items() if k.startswith(f"closed_loop/{c}/")}
        print(json.dumps({"cell": c, "overrides": a.overrides, "paper_asmc": PAPER_ASMC.get(c),
                          "wall_s": round(wall, 1), "commit": commit, **row}))


if __name__ == "__main__":
    main()
