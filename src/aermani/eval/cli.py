"""Compose and run one evaluation from a Hydra config (called by the root ``evaluate.py``).

eval=open_loop   : Table I row on the validation flight (normalized and physical RMSE per H component,
                   CRPS and 90% coverage for probabilistic models), H vs H_hat figure.
eval=closed_loop : Table II row, the pick-and-place mission under the adaptive controller.
model=none       : the controller alone (H_hat from the controller's prior only, no learned model).
"""

from __future__ import annotations

import logging
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from aermani.eval.metrics import markdown_table, write_metrics_json

log = logging.getLogger(__name__)
EVALS = ("open_loop", "closed_loop")


def _plain(node) -> dict:
    return OmegaConf.to_container(node, resolve=True) if node is not None else {}


def _checkpoint(cfg: DictConfig) -> str | None:
    if (cfg.get("model") or {}).get("name") == "none":
        return None
    if not cfg.get("ckpt_path"):
        raise ValueError("ckpt_path is required (a predictor.pt or .ckpt of a training run), or pass model=none")
    return str(cfg.ckpt_path)


def _table1(metrics: dict, method: str) -> str:
    from aermani.conventions import H_NAMES

    rows = [[method] + [f"{metrics[f'open_loop/rmse_norm/{h}']:.3f}" for h in H_NAMES]
            + [f"{metrics['open_loop/rmse_norm']:.3f}"]]
    rows.append([f"{method} [phys]"] + [f"{metrics[f'open_loop/rmse/{h}']:.3f}" for h in H_NAMES] + [""])
    return markdown_table(["method", *H_NAMES, "mean"], rows)


def open_loop(cfg: DictConfig, ckpt: str | None, out_dir: Path) -> dict:
    from aermani.data.datamodule import FlightDataModule
    from aermani.eval.open_loop import ZeroBatchPredictor, run_open_loop
    from aermani.runtime.batch import BatchPredictor

    predictor = BatchPredictor(ckpt, seed=cfg.seed) if ckpt else None  # refuses a bad checkpoint first
    spec = predictor.artifact.spec if predictor else None
    if spec is None:
        from aermani.models.base import WindowSpec

        spec = WindowSpec(history=cfg.window.history, horizon=cfg.window.horizon)
    dm = FlightDataModule(_plain(cfg.data), spec)
    if predictor:
        predictor.artifact.check_compatible(spec, dm.schema)
    frames, H = dm.validation_flight_windows()
    dm.setup()
    h_std = predictor.h_std if predictor else dm.normalizer.h_std.numpy()
    scorer = predictor if predictor else ZeroBatchPredictor()
    metrics = run_open_loop(scorer, frames, H, h_std, n_samples=int(cfg.eval.n_samples))
    method = predictor.artifact.model_name if predictor else "none"
    (out_dir / "table.md").write_text(_table1(metrics, method) + "\n")
    if cfg.eval.get("plots", True):
        import numpy as np

        from aermani.eval.plots import plot_residuals

        # The figure needs ~1500 points: draw it on evenly spaced windows, not a second full sampling pass.
        idx = np.arange(0, len(frames), max(1, len(frames) // 1500))
        pred = scorer.predict_batch(frames[idx])
        lo = hi = None
        if predictor and predictor.probabilistic:
            band = predictor.sample_batch(frames[idx], int(cfg.eval.n_samples))
            lo, hi = np.quantile(band, 0.05, axis=0), np.quantile(band, 0.95, axis=0)
        t = idx / float(dm.cfg["log_hz"])
        plot_residuals(t, H[idx, 0], pred, out_dir / "h_vs_hat.png", lo=lo, hi=hi,
                       title=f"open loop on the validation flight: {method}")
    return metrics


def closed_loop_config(cfg: DictConfig) -> dict:
    """The closed-loop runner's config (ClosedLoopConfig fields) from the composed eval config."""
    cl = {k: v for k, v in _plain(cfg.eval).items() if k not in ("name", "n_samples")}
    cl.update(controller=_plain(cfg.controller), mission=_plain(cfg.mission), sim=_plain(cfg.sim),
              # eval/closed_loop.yaml's predictor guards (clip_frames_std), overridden by the top-level options
              predictor={**dict(cl.get("predictor") or {}),
                         **{k: v for k, v in _plain(cfg.predictor).items() if v is not None}}, seed=int(cfg.seed))
    return cl


def closed_loop(cfg: DictConfig, ckpt: str | None, out_dir: Path) -> dict:
    from aermani.eval.closed_loop import run_closed_loop

    cl = closed_loop_config(cfg)
    if ckpt:
        from aermani.runtime.artifact import load_artifact

        load_artifact(ckpt)  # a missing, corrupt or foreign checkpoint fails here, before flying
    metrics = run_closed_loop(cl, predictor=ckpt, out_dir=out_dir)
    table = out_dir / "closed_loop_table.md"
    if table.exists():
        (out_dir / "table.md").write_text(table.read_text())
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
    for lg in _loggers(cfg):
        lg.log_metrics({k: v for k, v in metrics.items() if isinstance(v, (int, float))})
        lg.finalize("success")
    log.info("%s: %s", name, (out_dir / "table.md").read_text() if (out_dir / "table.md").exists() else metrics)
    return metrics


def _loggers(cfg: DictConfig) -> list:
    import hydra

    node = cfg.get("logger") or {}
    return [hydra.utils.instantiate(c) for c in node.values() if c is not None and "_target_" in c]
