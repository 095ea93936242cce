"""The refusals of an evaluation that need no flight and no scoring, run before ``eval.evaluate.evaluate``.

The runner is built from the eval node (its protocol validated: trials, payload masses, speeds the controller can
fly, the open loop's draws), the checkpoint opened weights-only (a crafted file is refused without running
anything) and checked by the runner (the closed loop flies the arm; the open loop checks the data as training
checks it). Every refusal is a UserError, reported on one line by the entry point.
"""

from __future__ import annotations

from omegaconf import DictConfig

from aermani.errors import user_input


def check_evaluation(cfg: DictConfig) -> tuple:
    """(runner, predictor), as eval.evaluate.prepare returns them, for evaluate(cfg, prepared)."""
    from aermani.eval.evaluate import prepare
    from aermani.accel.sampler import check_name

    with user_input():
        check_name((cfg.get("predictor") or {}).get("backend") or "auto")
        return prepare(cfg)
