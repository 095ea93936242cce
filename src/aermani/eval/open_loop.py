"""Open-loop evaluation: a residual predictor scored on held-out windows (paper Table I, docs/design.md §8), and its
runner.

The predictor sees physical frames (N, L+1, 3 D) and returns H_hat_t (N, D) physical, D = 6+n the vehicle's (the
first element of its horizon, the one handed to the controller). RMSE is reported in physical units and normalized by
h_std, the *training-set* standard deviation of H stored in the checkpoint's Normalizer, so the D components can be
averaged.

Point estimates. A deterministic predictor is scored on ``predict_batch``. A probabilistic one (with
``sample_batch(frames, n) -> (n, N, D)``) is scored on the mean of its first ``point_samples`` draws (one draw's
error carries the sampler's spread: about sqrt 2 times the mean's for a calibrated sampler), and the first draw
alone is scored as ``rmse_norm_1sample``; it also gets the sample CRPS (normalized units, mean over components)
and the coverage of the 5-95 % sample interval over ``n_samples`` draws. One set of max(n_samples, point_samples)
draws serves all of these. A predictor with ``sample_steps(frames, n) -> {step: (n, N, D)}`` (diffusion: H^0 and
H^1) is scored per step: step 0 under ``prefix``, step k under ``{prefix}_step{k}``.

Subsets: ``subsets={name: boolean mask over the windows}`` scores the same predictions on those windows again under
the prefix ``name`` (e.g. the windows just after a payload event), without drawing again.
Predictions are made in batches of ``batch_size`` windows. A control-affine predictor (model.config.residual=affine:
H_hat_t = a + B tau_t) is scored at the logged commands ``tau`` (N, S, D) of each window, tau_t the command the
data-collection controller applied at t (the open loop has no controller to solve for it).

``OpenLoopRunner`` is the evaluation runner (eval/runner.py): the validation flight, the events and controller-shift
flights (data/benchmark_flights.py), the H vs H_hat figure and Table I's row.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from aermani import console
from aermani.atomic_files import write_text
from aermani.conventions import dataclass_from_dict
from aermani.eval.metrics import coverage, crps_samples, markdown_table, rmse
from aermani.runtime.predictor_options import PredictorOptions
from aermani.vehicle import h_names

log = logging.getLogger(__name__)
RUNNER = "aermani.eval.open_loop.OpenLoopRunner"


@dataclass
class OpenLoopConfig:
    """eval=open_loop's schema (conf/eval/open_loop.yaml): the Table I protocol on the validation flight windows, the
    runner that scores it and the configs it scores with."""

    _target_: str = RUNNER
    name: str = "open_loop"
    n_samples: int = 32  # samples per window for CRPS / coverage90 (probabilistic models)
    # probabilistic models' point estimate: the mean of this many samples (the first of them is also scored alone:
    # rmse_norm_1sample); diffusion is scored at H^0 and H^1 (_step1)
    point_samples: int = 16
    batch_size: int = 2048
    # score every k-th window of the validation flight(s) (1: all; at 100 Hz and L = 10 neighbouring windows share
    # 10 of 11 frames)
    window_stride: int = 1
    # also score the events and controller-shift flights (data.validation.benchmark); their CRPS / coverage90 use
    # the point_samples draws
    benchmark: bool = True
    event_window_s: float = 2.0  # open_loop_events_post: windows whose current frame is within this long after an event
    plots: bool = True
    # The configs it scores with; conf/eval/open_loop.yaml wires in the run's (${data}, ...).
    seed: int = 0  # the draws of a probabilistic model
    data: Any = field(default_factory=dict)
    window: Any = field(default_factory=dict)  # the controller alone's window (a checkpoint brings its own)
    predictor: Any = field(default_factory=dict)  # PredictorOptions fields: how the checkpoint draws

    def __post_init__(self):
        if int(self.point_samples) < 1:
            raise ValueError(f"eval.point_samples must be >= 1, got {self.point_samples}")
        if int(self.n_samples) < 1:
            raise ValueError(f"eval.n_samples must be >= 1, got {self.n_samples}")
        if int(self.window_stride) < 1:
            raise ValueError(f"eval.window_stride must be >= 1, got {self.window_stride}")
        if int(self.batch_size) < 1:
            raise ValueError(f"eval.batch_size must be >= 1, got {self.batch_size}")
        if not float(self.event_window_s) > 0:
            raise ValueError(f"eval.event_window_s must be > 0 s, got {self.event_window_s}")
        self.predictor = PredictorOptions.from_cfg(self.predictor)


def _target(H) -> np.ndarray:
    H = np.asarray(H, float)
    if H.ndim == 3:  # (N, S, D) horizon targets: score H_t
        H = H[:, 0]
    if H.ndim != 2 or H.shape[1] < 6:
        raise ValueError(f"H must have shape (N, D) or (N, S, D) with D = 6+n >= 6 components, got {H.shape}")
    return H


def _batches(frames, batch_size):
    """Slices of ``frames`` under a progress bar: a diffusion model's sampling passes take minutes."""
    starts = range(0, len(frames), batch_size)
    with console.progress(len(starts), "open-loop scoring", "batches") as advance:
        for i in starts:
            yield frames[i:i + batch_size]
            advance()


def _batched(fn, frames, batch_size, axis):
    outs = [np.asarray(fn(f), float) for f in _batches(frames, batch_size)]
    return np.concatenate(outs, axis=axis)


def _batched_affine(predictor, frames, tau, batch_size) -> np.ndarray:
    """predict_batch(frames, tau) in batches of windows: a control-affine predictor at the logged commands."""
    tau = np.asarray(tau)
    if len(tau) != len(frames):
        raise ValueError(f"tau holds {len(tau)} windows' commands, frames {len(frames)}")
    return _batched(lambda i: predictor.predict_batch(frames[i], tau[i]), np.arange(len(frames)), batch_size, 0)


def _batched_steps(fn, frames, batch_size) -> dict:
    parts = [fn(f) for f in _batches(frames, batch_size)]
    return {k: np.concatenate([np.asarray(p[k], float) for p in parts], axis=1) for k in parts[0]}


def is_probabilistic(predictor) -> bool:
    return hasattr(predictor, "sample_batch") and bool(getattr(predictor, "probabilistic", True))


def draw(predictor, frames, n: int, batch_size: int) -> dict:
    """{step: (n, N, D)} physical draws; step 0 only unless the predictor has ``sample_steps``."""
    if hasattr(predictor, "sample_steps"):
        return _batched_steps(lambda f: predictor.sample_steps(f, n), frames, batch_size)
    return {0: _batched(lambda f: predictor.sample_batch(f, n), frames, batch_size, axis=1)}


def _rmse_keys(out: dict, prefix: str, key: str, pred, y, std, physical: bool) -> None:
    r_phys = rmse(pred, y, axis=0)
    r_norm = r_phys / std
    out[f"{prefix}/{key}"] = float(np.mean(r_norm))
    for i, name in enumerate(h_names(len(r_norm))):
        out[f"{prefix}/{key}/{name}"] = float(r_norm[i])
        if physical:
            out[f"{prefix}/rmse/{name}"] = float(r_phys[i])


def score(prefix: str, y, std, point, single=None, samples=None) -> dict:
    """Flat metrics of one set of predictions: point (N, D), optionally the single draw (N, D) and the draws
    (n, N, D) for CRPS and coverage. A deterministic predictor's single draw is its point estimate."""
    out = {f"{prefix}/n_windows": int(len(y))}
    _rmse_keys(out, prefix, "rmse_norm", point, y, std, physical=True)
    _rmse_keys(out, prefix, "rmse_norm_1sample", point if single is None else single, y, std, physical=False)
    if samples is not None:
        c = crps_samples(samples / std, y / std)
        cov = coverage(samples, y, 0.05, 0.95)
        out[f"{prefix}/crps"] = float(np.mean(c))
        out[f"{prefix}/coverage90"] = float(np.mean(cov))
        for i, name in enumerate(h_names(len(c))):
            out[f"{prefix}/crps/{name}"] = float(c[i])
            out[f"{prefix}/coverage90/{name}"] = float(cov[i])
    return out


def run_open_loop(predictor, frames, H, h_std, n_samples: int = OpenLoopConfig.n_samples,
                  point_samples: int = OpenLoopConfig.point_samples, batch_size: int = OpenLoopConfig.batch_size,
                  prefix: str = "open_loop", subsets: dict | None = None, tau=None) -> dict:
    """Score ``predictor`` (``.predict_batch(frames) -> (N, D)``, optional ``.sample_batch(frames, n)``,
    optional ``.sample_steps(frames, n)``) as the module docstring says.

    frames: (N, L+1, 3 D + oracle inputs) physical; H: (N, D) or (N, S, D) physical (D = 6+n, the vehicle's);
    h_std: (D,) training-set std of H. Returns flat metrics: {prefix}/rmse_norm, {prefix}/rmse_norm/H1..HD,
    {prefix}/rmse/H1..HD, {prefix}/rmse_norm_1sample (and per component), {prefix}/n_windows, and {prefix}/crps,
    {prefix}/coverage90 (and per component), {prefix}/point_samples for probabilistic predictors. tau: (N, S, D)
    physical logged commands, for a control-affine predictor (module docstring); None for every other."""
    frames = np.asarray(frames)
    y = _target(H)
    if frames.ndim != 3 or len(frames) != len(y) or frames.shape[2] < 3 * y.shape[1]:  # + any oracle inputs
        raise ValueError(f"frames must be (N, L+1, {3 * y.shape[1]} + oracle inputs) with N = {len(y)} windows, "
                         f"got {frames.shape}")
    if len(y) == 0:
        raise ValueError("no windows to score (N = 0)")
    std = np.asarray(h_std, float).reshape(-1)
    if std.shape != (y.shape[1],) or np.any(~np.isfinite(std)) or np.any(std <= 0):
        raise ValueError(f"h_std must be {y.shape[1]} positive numbers (one per H component), got {h_std}")
    for name, v in (("n_samples", n_samples), ("point_samples", point_samples)):
        if int(v) < 1:
            raise ValueError(f"{name} must be >= 1, got {v}")
    masks = {}
    for name, m in (subsets or {}).items():
        m = np.asarray(m, bool)
        if m.shape != (len(y),):
            raise ValueError(f"subset {name!r} mask has shape {m.shape}, expected ({len(y)},)")
        masks[name] = m
    if tau is not None:
        if is_probabilistic(predictor):
            raise ValueError("tau (the logged commands) is scored with a deterministic control-affine predictor; "
                             "this one is probabilistic")
        pred = _batched_affine(predictor, frames, tau, batch_size)
        if pred.shape != y.shape:
            raise ValueError(f"predict_batch returned {pred.shape}, expected {y.shape}")
        per_step = {0: (pred, None, None)}
    elif is_probabilistic(predictor):
        n_draw = max(int(n_samples), int(point_samples))
        draws = draw(predictor, frames, n_draw, batch_size)
        per_step = {}
        for step, s in draws.items():
            if s.shape != (n_draw, *y.shape):
                raise ValueError(f"draws of step {step} have shape {s.shape}, expected {(n_draw, *y.shape)}")
            per_step[step] = (s[:int(point_samples)].mean(0), s[0], s[:int(n_samples)])
    else:
        pred = _batched(predictor.predict_batch, frames, batch_size, axis=0)
        if pred.shape != y.shape:
            raise ValueError(f"predict_batch returned {pred.shape}, expected {y.shape}")
        per_step = {0: (pred, None, None)}
    out = {}
    for name, m in {prefix: np.ones(len(y), bool), **masks}.items():
        if not m.any():
            continue
        for step, (point, single, samples) in per_step.items():
            p = name if step == 0 else f"{name}_step{step}"
            out.update(score(p, y[m], std, point[m], None if single is None else single[m],
                             None if samples is None else samples[:, m]))
            if samples is not None:
                out[f"{p}/point_samples"] = int(point_samples)
    return out


class OraclePredictor:
    """Returns the true H (tests, sanity checks): built with the targets, indexed by call order."""

    probabilistic = False

    def __init__(self, H):
        self._H = _target(H)
        self._i = 0

    def predict_batch(self, frames):
        out = self._H[self._i:self._i + len(frames)]
        self._i += len(frames)
        return out


class ZeroBatchPredictor:
    """H_hat = 0 for every window: its RMSE equals the RMS of H."""

    probabilistic = False

    def predict_batch(self, frames):
        frames = np.asarray(frames)
        return np.zeros((len(frames), frames.shape[-1] // 3))


TABLE1_SUMMARY = ["mean", "1 sample", "events", "after events", "ctrl shift", "CRPS", "cov90"]


def table1_headers(h_dim: int) -> list[str]:
    """Table I's columns for a vehicle with h_dim = 6+n residual components."""
    return ["method", *h_names(h_dim), *TABLE1_SUMMARY]


def metrics_h_dim(metrics: dict, prefix: str = "open_loop") -> int:
    """How many H components a run's metrics score (H1..HD under {prefix}/rmse_norm/)."""
    d = 0
    while f"{prefix}/rmse_norm/H{d + 1}" in metrics or f"{prefix}_step1/rmse_norm/H{d + 1}" in metrics:
        d += 1
    return d


def table1_rows(metrics: dict, method: str) -> list[list[str]]:
    """Table I rows of one run's metrics: the point estimate per component and its mean, the single-sample mean,
    the events flight (all windows, and those just after an event), the controller-shift flight, CRPS and coverage.
    A run scored at H^1 too (diffusion) gets a second row; the closed loop flies H^1 unless told otherwise."""
    has_h1 = "open_loop_step1/rmse_norm" in metrics
    rows = []
    for step, label in (("", f"{method} H^0" if has_h1 else method), ("_step1", f"{method} H^1 (closed loop)")):
        if f"open_loop{step}/rmse_norm" not in metrics:
            continue
        get = lambda key: metrics.get(key)  # noqa: E731
        cells = [get(f"open_loop{step}/rmse_norm/{h}") for h in h_names(metrics_h_dim(metrics))]
        cells += [get(f"open_loop{step}/rmse_norm"), get(f"open_loop{step}/rmse_norm_1sample")]
        cells += [get(f"{p}{step}/rmse_norm") for p in ("open_loop_events", "open_loop_events_post", "open_loop_shift")]
        cells += [get(f"open_loop{step}/crps"), get(f"open_loop{step}/coverage90")]
        rows.append([label] + ["n/a" if v is None else f"{v:.3f}" for v in cells])
    return rows


class OpenLoopRunner:
    """Table I as an evaluation runner (eval/runner.py), built from OpenLoopConfig's fields (the eval=open_loop node;
    its settings are refused here, before any scoring). out_dir: where h_vs_hat.png and table.md go (None: nothing
    is written)."""

    def __init__(self, out_dir=None, **config):
        self.cfg = dataclass_from_dict(OpenLoopConfig, config, "eval")
        self.name = self.cfg.name
        self.out_dir = None if out_dir is None else Path(out_dir)

    def check(self, predictor) -> None:
        """Refuse, before any work, data this predictor (an Artifact, or None: the controller alone) cannot score:
        another data schema or vehicle, a window the data cannot cut, unreadable or missing data."""
        from aermani.conventions import DATA_SCHEMA
        from aermani.data.config import resolve, window_dims
        from aermani.data.sources import check_before_work
        from aermani.models.base import WindowSpec
        from aermani.vehicle import vehicle_from_config

        data = dict(self.cfg.data)
        vehicle = vehicle_from_config(data.get("vehicle"), "data.vehicle")
        if predictor is not None:
            predictor.check_compatible(None, DATA_SCHEMA, vehicle)
        else:
            WindowSpec.from_cfg(self.cfg.window, **window_dims(resolve(data)))
        check_before_work(data)

    def run(self, predictor) -> dict:
        """Score ``predictor`` (an Artifact, or None: H_hat = 0) and return the flat metrics."""
        from aermani.data.datamodule import FlightDataModule
        from aermani.runtime.batch import BatchPredictor

        ol = self.cfg
        # diffusion draws through predictor.backend, as the closed loop flies
        batch = (BatchPredictor(predictor, seed=ol.seed, **ol.predictor.batch_kwargs()) if predictor is not None
                 else None)
        spec = batch.artifact.spec if batch else dict(ol.window)  # the controller alone: the window config's L, S
        dm = FlightDataModule(dict(ol.data), spec)
        if batch:
            batch.artifact.check_compatible(spec, dm.schema, dm.vehicle)
        frames, H = dm.validation_flight_windows()
        frames, H = frames[::ol.window_stride], H[::ol.window_stride]
        # a control-affine model is scored at the logged commands tau_t (module docstring)
        tau = dm.validation_flight_tau()[::ol.window_stride] if batch and batch.affine else None
        dm.setup()
        h_std = batch.h_std if batch else dm.normalizer.h_std.numpy()
        scorer = batch if batch else ZeroBatchPredictor()
        score_kw = dict(n_samples=ol.n_samples, point_samples=ol.point_samples, batch_size=ol.batch_size)
        metrics = run_open_loop(scorer, frames, H, h_std, tau=tau, **score_kw)
        metrics.update(self._benchmark_metrics(scorer, h_std, dm.spec, score_kw, dm.oracle, tau is not None))
        if tau is not None:
            metrics["open_loop/affine"] = 1  # scored at the logged commands (table1_markdown says so)
        method = batch.artifact.model_name if batch else "none"
        if self.out_dir is not None:
            if ol.plots:
                self._plot(batch, scorer, frames, H, float(dm.cfg["log_hz"]), dm.vehicle.joint_names, method, tau)
            # The table last (metrics.json follows): a run that fails before leaves none that looks finished.
            write_text(self.out_dir / "table.md", table1_markdown(metrics, method, ol.point_samples) + "\n")
        return metrics

    def _benchmark_metrics(self, scorer, h_std, spec, score_kw: dict, oracle: tuple[str, ...],
                           affine: bool = False) -> dict:
        """The events and controller-shift flights (data/benchmark_flights.py), scored like the validation flight;
        their windows carry the training windows' oracle inputs (and, for a control-affine model, their logged
        commands)."""
        from aermani.data import benchmark_flights

        ol = self.cfg
        if not ol.benchmark or ol.data.get("source") != "sim":
            log.info("benchmark flights skipped (eval.benchmark=false or a non-simulated data source)")
            return {}
        flights = benchmark_flights.windows(dict(ol.data), int(spec.history), int(spec.horizon), ol.event_window_s,
                                            oracle, commands=affine)
        # Their CRPS and coverage use the point estimate's draws only: three times the windows of the validation
        # flight, so no extra draws beyond the point estimate's.
        score_kw = {**score_kw, "n_samples": min(score_kw["n_samples"], score_kw["point_samples"])}
        taus = flights.get("tau", {"events": None, "shift": None})
        ev_frames, ev_H, ev_mask = flights["events"]
        out = run_open_loop(scorer, ev_frames, ev_H, h_std, prefix="open_loop_events",
                            subsets={"open_loop_events_post": ev_mask}, tau=taus["events"], **score_kw)
        out.update(run_open_loop(scorer, *flights["shift"], h_std, prefix="open_loop_shift", tau=taus["shift"],
                                 **score_kw))
        return out

    def _plot(self, batch, scorer, frames, H, log_hz: float, joint_names, method: str, tau=None) -> None:
        """h_vs_hat.png: H against the prediction (and a probabilistic model's 5-95% band) over the validation
        flight, on about 1500 evenly spaced windows rather than a second full sampling pass."""
        from aermani.eval.plots import plot_residuals

        ol = self.cfg
        idx = np.arange(0, len(frames), max(1, len(frames) // 1500))
        lo = hi = None
        if batch and batch.probabilistic:
            band = batch.sample_batch(frames[idx], max(ol.n_samples, ol.point_samples))
            pred = band[:ol.point_samples].mean(0)  # the scored point estimate
            lo, hi = np.quantile(band, 0.05, axis=0), np.quantile(band, 0.95, axis=0)
        else:
            pred = scorer.predict_batch(frames[idx]) if tau is None else scorer.predict_batch(frames[idx], tau[idx])
        plot_residuals(idx / log_hz, H[idx, 0], pred, self.out_dir / "h_vs_hat.png", lo=lo, hi=hi,
                       joint_names=joint_names, title=f"open loop on the validation flight: {method}")


def table1_markdown(metrics: dict, method: str, point_samples: int) -> str:
    """table.md of one open-loop run: what the columns score, then Table I's row(s)."""
    note = (f"Normalized RMSE of H_t. Probabilistic models: point estimate = mean of {point_samples} samples "
            "(eval.point_samples); '1 sample' scores one draw. events: the grasp/release flight (after events: "
            "windows within eval.event_window_s of an event); ctrl shift: the lemniscate flown by the ASMC.\n\n")
    if metrics.get("open_loop/affine"):
        note += ("Control-affine model (model.config.residual=affine): H_hat_t = a + B tau_t scored at the logged "
                 "command tau_t of each flight.\n\n")
    return note + markdown_table(table1_headers(metrics_h_dim(metrics)), table1_rows(metrics, method))
