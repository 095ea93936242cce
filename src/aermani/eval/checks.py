"""The refusals of an evaluation that need no flight and no scoring, run before ``eval.evaluate.evaluate``.

The checkpoint is opened weights-only (a crafted file is refused without running anything), the closed-loop
protocol is validated (trials, payload masses, speeds the controller can fly), the data (open loop) checked as
training checks it. Every refusal is a UserError, reported on one line by the entry point.
"""

from __future__ import annotations

from omegaconf import DictConfig

from aermani.conventions import to_plain
from aermani.errors import user_input


def check_evaluation(cfg: DictConfig) -> None:
    from aermani.conventions import DATA_SCHEMA
    from aermani.eval.evaluate import EVALS, _checkpoint, check_flies_in_sim, closed_loop_config
    from aermani.runtime.artifact import load_artifact
    from aermani.runtime.backends import check_name

    with user_input():
        if cfg.eval.name not in EVALS:
            raise ValueError(f"eval={cfg.eval.name!r}; choose one of {EVALS}")
        check_name((cfg.get("predictor") or {}).get("backend") or "auto")
        ckpt = _checkpoint(cfg)
        art = load_artifact(ckpt) if ckpt else None
        if cfg.eval.name == "closed_loop":
            from aermani.eval.closed_loop import ClosedLoopConfig, validate

            validate(ClosedLoopConfig.from_dict(closed_loop_config(cfg)))
            if art is not None:
                check_flies_in_sim(art)
            return
        from aermani.data.config import resolve, window_dims
        from aermani.data.sources import check_before_work
        from aermani.eval.open_loop import OpenLoopConfig
        from aermani.models.base import WindowSpec
        from aermani.vehicle import vehicle_from_config

        OpenLoopConfig(**to_plain(cfg.eval))  # the protocol's own checks (point_samples, ...), before any work
        data = to_plain(cfg.data)
        vehicle = vehicle_from_config(data.get("vehicle"), "data.vehicle")
        if art is not None:
            art.check_compatible(None, DATA_SCHEMA, vehicle)
        else:
            WindowSpec.from_cfg(cfg.window, **window_dims(resolve(data)))
        check_before_work(data)
