"""Closed-loop tracking as a validation score, for selecting checkpoints on what the paper claims (Table II).

Every ``every_n_validations`` validations of a fit (the first included, so the score exists from the first
checkpoint on, and the first of a resumed fit) and at the final validation, the module's current evaluation
weights fly the closed-loop runner (eval/closed_loop.py, the one evaluate.py eval=closed_loop uses) with the
callback's own protocol, and the mean over its cells of the position RMSE is logged as ``val/closed_loop_rmse``
(NaN when every trial of a cell failed; ``val/closed_loop_failures`` counts the failed trials). Off by default:
``python train.py callbacks=closed_loop_score`` (conf/callbacks/closed_loop_score.yaml: the default callbacks, this
one, and ``checkpoints/closed_loop_best.ckpt`` for the lowest score).

The flights run in the training process, one after another (``runner.workers: 1``: no fork of a process that may
hold a GPU). Under DDP rank 0 flies and every rank logs its score.
"""

from __future__ import annotations

import math

import lightning as L
from lightning.pytorch.trainer.states import TrainerFn

from aermani.eval.closed_loop import check_flies_in_sim
from aermani.eval.metrics import cell_name
from aermani.eval.runner import build_runner

SCORE = "val/closed_loop_rmse"
FAILURES = "val/closed_loop_failures"


class ClosedLoopScore(L.Callback):
    """runner: the closed-loop runner's config node (eval=closed_loop's fields, its configs wired in); vehicle: the
    training data's (data.vehicle), which the closed loop must fly. Both are refused here, before any work."""

    def __init__(self, runner, vehicle=None, every_n_validations: int = 1):
        from aermani.vehicle import vehicle_from_config

        if isinstance(every_n_validations, bool) or not isinstance(every_n_validations, int) \
                or every_n_validations < 1:
            raise ValueError(f"callbacks.closed_loop_score.every_n_validations={every_n_validations!r}; allowed: an "
                             "integer >= 1")
        check_flies_in_sim(vehicle_from_config(vehicle, "data.vehicle"), "the training data (data.vehicle)",
                           "train it without callbacks=closed_loop_score")
        self.runner = build_runner(runner, "callbacks.closed_loop_score.runner")
        self.every = every_n_validations
        self.validations = 0  # the fit's validations so far (sanity checks not counted); kept in checkpoints

    def state_dict(self) -> dict:
        return {"validations": self.validations}

    def load_state_dict(self, state_dict: dict) -> None:
        self.validations = int(state_dict.get("validations", 0))

    def on_validation_epoch_end(self, trainer, pl_module) -> None:
        if trainer.sanity_checking:
            return
        if trainer.state.fn == TrainerFn.FITTING:
            self.validations += 1
            due = (self.validations - 1) % self.every == 0 or SCORE not in trainer.callback_metrics
            if not due:
                return
        score, failures = trainer.strategy.broadcast(self._fly(pl_module) if trainer.is_global_zero else None)
        pl_module.log(SCORE, score, sync_dist=True)  # equal on every rank
        pl_module.log(FAILURES, float(failures), sync_dist=True)

    def _fly(self, pl_module) -> tuple[float, int]:
        import random

        import numpy as np
        import torch

        from aermani.runtime.artifact import artifact_from_dict

        # Rebuilding the model draws initial weights: the training's random streams are left as they were.
        states = random.getstate(), np.random.get_state()
        with torch.random.fork_rng(devices=[]):
            try:
                predictor = artifact_from_dict(pl_module.artifact(), "the module's current weights")  # a CPU copy
                metrics = self.runner.run(predictor)
            finally:
                random.setstate(states[0])
                np.random.set_state(states[1])
        cfg = self.runner.cfg
        cells = [metrics[f"closed_loop/{cell_name(p, v)}/rmse_mean"] for p in cfg.payloads_g for v in cfg.speeds]
        score = float("nan") if any(math.isnan(c) for c in cells) else sum(cells) / len(cells)
        return score, int(metrics["closed_loop/failures"])
