"""Compose and run one evaluation from a Hydra config (called by the root ``evaluate.py``).

eval=open_loop   : Table I row on the validation flight (normalized and physical RMSE per H component, the
                   mean of eval.point_samples draws for probabilistic models and one draw beside it, diffusion at H^0
                   and H^1, CRPS and 90% coverage), the events and controller-shift flights, H vs H_hat figure.
eval=closed_loop : Table II row, the pick-and-place mission under the adaptive controller.
model=none       : the controller alone (H_hat from the controller's prior only, no learned model).
"""

from __future__ import annotations

import logging
from pathlib import Path

from omegaconf import DictConfig

from aermani.atomic_files import write_text
from aermani.conventions import to_plain
from aermani.eval.metrics import markdown_table, write_metrics_json
from aermani.run_loggers import build_loggers, finish_wandb, log_figures

log = logging.getLogger(__name__)
EVALS = ("open_loop", "closed_loop")


def _checkpoint(cfg: DictConfig) -> str | None:
    if (cfg.get("model") or {}).get("name") == "none":
        return None
    if not cfg.get("ckpt_path"):
        raise ValueError("ckpt_path is required (a training run's predictor or .ckpt), or pass model=none")
    return str(cfg.ckpt_path)


def _table1(metrics: dict, method: str, point_samples: int) -> str:
    from aermani.eval.open_loop import metrics_h_dim, table1_headers, table1_rows

    note = (f"Normalized RMSE of H_t. Probabilistic models: point estimate = mean of {point_samples} samples "
            "(eval.point_samples); '1 sample' scores one draw. events: the grasp/release flight (after events: "
            "windows within eval.event_window_s of an event); ctrl shift: the lemniscate flown by the ASMC.\n\n")
    return note + markdown_table(table1_headers(metrics_h_dim(metrics)), table1_rows(metrics, method))


def _benchmark_metrics(cfg: DictConfig, ol, scorer, h_std, spec, score_kw: dict, oracle: tuple[str, ...]) -> dict:
    """The events and controller-shift flights (data/benchmark_flights.py), scored like the validation flight."""
    from aermani.data import benchmark_flights as benchmark
    from aermani.eval.open_loop import run_open_loop

    if not ol.benchmark or cfg.data.source != "sim":
        log.info("benchmark flights skipped (eval.benchmark=false or a non-simulated data source)")
        return {}
    flights = benchmark.windows(to_plain(cfg.data), int(spec.history), int(spec.horizon), ol.event_window_s, oracle)
    # Their CRPS and coverage use the point estimate's draws only: three times the windows of the validation
    # flight, so no extra draws beyond the point estimate's.
    score_kw = {**score_kw, "n_samples": min(score_kw["n_samples"], score_kw["point_samples"])}
    ev_frames, ev_H, ev_mask = flights["events"]
    out = run_open_loop(scorer, ev_frames, ev_H, h_std, prefix="open_loop_events",
                        subsets={"open_loop_events_post": ev_mask}, **score_kw)
    out.update(run_open_loop(scorer, *flights["shift"], h_std, prefix="open_loop_shift", **score_kw))
    return out


def open_loop(cfg: DictConfig, ckpt: str | None, out_dir: Path) -> dict:
    from aermani.data.datamodule import FlightDataModule
    from aermani.eval.open_loop import OpenLoopConfig, ZeroBatchPredictor, run_open_loop
    from aermani.runtime.batch import BatchPredictor
    from aermani.runtime.predictor_options import PredictorOptions

    ol = OpenLoopConfig(**to_plain(cfg.eval))
    # refuses a bad checkpoint first; diffusion draws through predictor.backend, as the closed loop flies
    predictor = (BatchPredictor(ckpt, seed=cfg.seed, **PredictorOptions.from_cfg(cfg.predictor).batch_kwargs())
                 if ckpt else None)
    spec = predictor.artifact.spec if predictor else None
    if spec is None:  # the controller alone: the window config's L and S, the data's vehicle's widths
        spec = to_plain(cfg.window)
    dm = FlightDataModule(to_plain(cfg.data), spec)
    if predictor:
        predictor.artifact.check_compatible(spec, dm.schema, dm.vehicle)
    frames, H = dm.validation_flight_windows()
    frames, H = frames[::ol.window_stride], H[::ol.window_stride]
    dm.setup()
    h_std = predictor.h_std if predictor else dm.normalizer.h_std.numpy()
    scorer = predictor if predictor else ZeroBatchPredictor()
    score_kw = dict(n_samples=ol.n_samples, point_samples=ol.point_samples, batch_size=ol.batch_size)
    metrics = run_open_loop(scorer, frames, H, h_std, **score_kw)
    metrics.update(_benchmark_metrics(cfg, ol, scorer, h_std, dm.spec, score_kw, dm.oracle))
    method = predictor.artifact.model_name if predictor else "none"
    if ol.plots:
        import numpy as np

        from aermani.eval.plots import plot_residuals

        # The figure needs ~1500 points: draw it on evenly spaced windows, not a second full sampling pass.
        idx = np.arange(0, len(frames), max(1, len(frames) // 1500))
        lo = hi = None
        if predictor and predictor.probabilistic:
            band = predictor.sample_batch(frames[idx], max(ol.n_samples, ol.point_samples))
            pred = band[:ol.point_samples].mean(0)  # the scored point estimate
            lo, hi = np.quantile(band, 0.05, axis=0), np.quantile(band, 0.95, axis=0)
        else:
            pred = scorer.predict_batch(frames[idx])
        t = idx / float(dm.cfg["log_hz"])
        plot_residuals(t, H[idx, 0], pred, out_dir / "h_vs_hat.png", lo=lo, hi=hi,
                       joint_names=dm.vehicle.joint_names,
                       title=f"open loop on the validation flight: {method}")
    # The summary last (metrics.json follows in evaluate): a run that fails before leaves none that looks finished.
    write_text(out_dir / "table.md", _table1(metrics, method, ol.point_samples) + "\n")
    return metrics


def check_flies_in_sim(artifact) -> None:
    """The closed loop flies the simulated arm: a model of another vehicle has nothing to predict there."""
    from aermani.errors import UserError
    from aermani.vehicle import arm_vehicle

    if artifact.vehicle != arm_vehicle():
        raise UserError(f"eval=closed_loop flies the simulated arm vehicle; this checkpoint is vehicle "
                        f"{artifact.vehicle.name!r}'s (score it with eval=open_loop on its data)")


def closed_loop_config(cfg: DictConfig) -> dict:
    """The closed-loop runner's config (ClosedLoopConfig fields) from the composed eval config."""
    from aermani.runtime.predictor_options import PredictorOptions

    return {**to_plain(cfg.eval), "controller": to_plain(cfg.controller), "mission": to_plain(cfg.mission),
            "sim": to_plain(cfg.sim), "predictor": PredictorOptions.from_cfg(cfg.predictor).online_kwargs(),
            "seed": int(cfg.seed)}


def closed_loop(cfg: DictConfig, ckpt: str | None, out_dir: Path) -> dict:
    from aermani.eval.closed_loop import run_closed_loop

    cl = closed_loop_config(cfg)
    if ckpt:
        from aermani.runtime.artifact import load_artifact

        check_flies_in_sim(load_artifact(ckpt))  # a missing, corrupt, foreign or other vehicle's: before flying
    metrics = run_closed_loop(cl, predictor=ckpt, out_dir=out_dir)
    table = out_dir / "closed_loop_table.md"
    if table.exists():
        write_text(out_dir / "table.md", table.read_text())
    return metrics


def evaluate(cfg: DictConfig) -> dict:
    name = cfg.eval.name
    if name not in EVALS:
        raise ValueError(f"eval={name!r}; choose one of {EVALS}")
    out_dir = Path(cfg.paths.output_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    ckpt = _checkpoint(cfg)
    metrics = (open_loop if name == "open_loop" else closed_loop)(cfg, ckpt, out_dir)
    write_metrics_json(out_dir / "metrics.json", metrics)
    loggers = build_loggers(cfg.get("logger"))
    for lg in loggers:
        lg.log_metrics({k: v for k, v in metrics.items() if isinstance(v, (int, float))})
    log_figures(loggers, {p.stem: p for p in [out_dir / "h_vs_hat.png", *sorted(out_dir.glob("plots/*.png"))]})
    for lg in loggers:
        lg.finalize("success")
    finish_wandb(loggers)
    log.info("%s: %s", name, (out_dir / "table.md").read_text() if (out_dir / "table.md").exists() else metrics)
    return metrics
