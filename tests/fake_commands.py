"""Stand-ins for train.py and evaluate.py in the tests of the experiment plans: each writes, from its command line's
own overrides and in milliseconds, what the real command leaves behind for a plan's skip rule and readers (a
metrics.json, the predictor folder, a learning curve). The same stand-in produced tests/data/plan_commands/ from the
bash scripts the plans replace (capture.sh there), so both sides saw the same results.

The stand-in's results: a search run scores |log10(lr / 0.002)| (the rate nearest 0.002 wins); gpt2's learning curve
falls by 40% over its last third while it trains fewer than FALLING_BELOW steps (so the budget rule doubles it),
every other curve is flat; closed-form models train 0 steps and have no curve. Each file it writes is stamped at
least 1 ms after the previous one, so "newer than" follows the order of the commands whatever the clock's
resolution (a file system's timestamps can be a few ms coarse, and in-process stand-ins run microseconds apart).
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

CLOSED_FORM = ("linear", "sysid")
FALLING_BELOW = 1000
_last_stamp_ns = 0


def write(path: Path, data: bytes | str) -> None:
    """Write a stand-in's file, stamped at least 1 ms after the one before."""
    global _last_stamp_ns
    part = path.with_name(path.name + ".part")  # whole or not at all, as the real commands write: a plan's
    part.write_bytes(data) if isinstance(data, bytes) else part.write_text(data)  # follow-up reads beside a run
    _last_stamp_ns = max(time.time_ns(), _last_stamp_ns + 1_000_000)
    os.utime(part, ns=(_last_stamp_ns, _last_stamp_ns))
    os.replace(part, path)


def overrides(command) -> dict[str, str]:
    """key -> value of the command's `key=value` words."""
    return dict(w.split("=", 1) for w in command if "=" in w and not w.startswith("-"))


def fake(command) -> None:
    """Do what `command` (train.py or evaluate.py and its overrides; the interpreter left out) would leave behind."""
    script, o = command[0], overrides(command[1:])
    folder = Path(o["hydra.run.dir"])
    folder.mkdir(parents=True, exist_ok=True)
    if script == "train.py":
        _train(folder, o)
    elif script == "evaluate.py":
        _evaluate(folder, o)
    else:
        raise ValueError(f"fake_commands: no stand-in for {script}")


def _train(folder: Path, o: dict) -> None:
    model, steps = o.get("model", "regime_diffusion"), int(o.get("trainer.max_steps", 3000))
    lr = float(o.get("model.optimizer.lr", "0.002"))
    closed_form = model in CLOSED_FORM
    metrics = {"train/steps": 0 if closed_form else steps, "train/wall_s": 1.0,
               "val/rmse_norm": round(abs(math.log10(lr / 0.002)), 6)}
    (folder / "predictor").mkdir(exist_ok=True)  # the artifact folder train.py writes; stamped as its file
    write(folder / "predictor" / "config.json", "{}")
    os.utime(folder / "predictor", ns=(_last_stamp_ns, _last_stamp_ns))
    if not closed_form:
        every = int(o.get("trainer.val_check_interval", 250))
        at = list(range(every, steps + 1, every))
        falling = model == "gpt2" and steps < FALLING_BELOW
        rows = "".join(f"{s},{0.5 - 0.2 * i / max(1, len(at) - 1) if falling else 0.3}\n" for i, s in enumerate(at))
        (folder / "csv").mkdir(exist_ok=True)
        write(folder / "csv" / "metrics.csv", "step,val/rmse_norm\n" + rows)
    write(folder / "metrics.json", json.dumps(metrics))


def _evaluate(folder: Path, o: dict) -> None:
    if o["eval"] == "closed_loop":
        metrics = {"closed_loop/trials": int(o.get("eval.trials", 10)), "closed_loop/failures": 0,
                   "closed_loop/p300_v0.5/rmse_mean": 0.1, "closed_loop/p300_v0.5/rmse_std": 0.01}
    else:
        metrics = {"open_loop/rmse_norm": 0.2}
    write(folder / "metrics.json", json.dumps(metrics))
