"""Which checkpoint a training run resumes from, and the refusal of one that belongs to another run.

A checkpoint is opened weights-only (runtime.artifact.read_checkpoint) and compared with the run's config before
Lightning sees it: a crafted file never reaches Lightning's own loader, and a run is never continued with another
window, model, data schema, vehicle or data (which would write a predictor labelled with the new config, half
trained on the old): the data by its content key (data/store.py content_key), recorded in every checkpoint.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

from aermani.conventions import DATA_SCHEMA
from aermani.errors import MissingFileError, UserError
from aermani.runtime.artifact import artifact_entry, artifact_vehicle, read_checkpoint
from aermani.runtime.artifact_integrity import check_finite_weights, check_integrity
from aermani.vehicle import Vehicle

log = logging.getLogger(__name__)
DATA_KEY_LABEL = "data content key (store.content_key: other data)"


def resume_path(cfg, out_dir: Path) -> str | None:
    """ckpt_path when given, else the run folder's checkpoints/last.ckpt when it exists and resume is on."""
    if cfg.get("ckpt_path"):
        path = Path(cfg.ckpt_path)
        if path.is_dir():
            raise UserError(f"ckpt_path={cfg.ckpt_path} is a folder (a predictor artifact holds no training state); "
                            "pass a checkpoints/*.ckpt of a training run, or ckpt_path=null to start fresh")
        if not path.is_file():
            raise MissingFileError(f"ckpt_path={cfg.ckpt_path} does not exist (a .ckpt of a training run, "
                                   "or ckpt_path=null to start fresh)")
        return str(path)
    last = Path(out_dir) / "checkpoints" / "last.ckpt"
    if cfg.get("resume", True) and last.is_file():
        return str(last)
    return None


def _as_lists(v):
    """Tuples and lists compare equal (a checkpoint may hold either for the same config value)."""
    if isinstance(v, (list, tuple)):
        return [_as_lists(x) for x in v]
    if isinstance(v, dict):
        return {k: _as_lists(x) for k, x in v.items()}
    return v


def differences(art: dict, history: int, horizon: int, model_name: str, model_config: dict,
                execution_keys: tuple[str, ...] = (), vehicle: Vehicle | None = None,
                data_key: str | None = None) -> list[str]:
    """'key: checkpoint value vs this run's value' for every setting that must match to continue training (the
    model's execution_keys need not: they choose how, not what, it computes). ``data_key``: the content key of
    this run's dataset (store.content_key), compared when both it and the checkpoint's are known."""
    spec, meta = art.get("spec", {}), art.get("meta", {})
    pairs = [("window.history", spec.get("history"), history), ("window.horizon", spec.get("horizon"), horizon),
             ("model.name", art.get("model_name"), model_name), ("data schema", meta.get("schema"), DATA_SCHEMA)]
    if vehicle is not None:
        pairs.append(("vehicle", artifact_vehicle(meta).as_dict(), vehicle.as_dict()))
    if data_key is not None and meta.get("data_key") is not None:
        pairs.append((DATA_KEY_LABEL, meta["data_key"], data_key))
    if art.get("model_name") == model_name:  # another model's config differs everywhere; its name says enough
        # a setting added since the checkpoint was written: it trained as that setting's default
        defaults = _config_defaults(model_name)
        stored, current = {**defaults, **art.get("model_config", {})}, {**defaults, **model_config}
        for k in sorted((set(stored) | set(current)) - set(execution_keys)):
            pairs.append((f"model.config.{k}", stored.get(k), current.get(k)))
    return [f"{k}={_as_lists(a)!r} in the checkpoint, {_as_lists(b)!r} in this run" for k, a, b in pairs
            if _as_lists(a) != _as_lists(b)]


def _config_defaults(model_name: str) -> dict:
    """Each model setting's default, from the model's config schema ({} for a name this version lacks)."""
    import dataclasses

    from aermani.models.registry import MODELS, config_class

    if model_name not in MODELS:
        return {}
    return {f.name: f.default if f.default is not dataclasses.MISSING else f.default_factory()
            for f in dataclasses.fields(config_class(model_name))
            if f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING}


def check_resume(path: str, cfg, model, vehicle: Vehicle, data_key: str | None) -> None:
    """Refuse (UserError) a checkpoint that is not a Lightning checkpoint of an aermani run, holds non-finite or
    edited weights, or whose window, model, data schema, vehicle or data differs from this run's; `model` is the
    model this config builds (for its full config), `data_key` the content key of this run's dataset (None: not
    generated yet; then the LitModule compares when it loads the checkpoint)."""
    raw = read_checkpoint(path)
    if not all(k in raw for k in ("state_dict", "loops", "global_step")):
        raise UserError(f"cannot resume from {path}: not a Lightning checkpoint (a predictor.pt holds no training "
                        "state); pass a checkpoints/*.ckpt of a training run")
    art = artifact_entry(raw, path)
    check_integrity(art, f"cannot resume from {path}")
    check_finite_weights(raw["state_dict"], f"cannot resume from {path}", "training weight")
    diff = differences(art, int(cfg.window.history), int(cfg.window.horizon), str(cfg.model.name),
                       dict(model.config), model.execution_keys, vehicle, data_key)
    if diff:
        raise UserError(f"cannot resume from {path}: {'; '.join(diff)}; {start_fresh(cfg)}")
    log.info("resuming from %s (step %d)", path, int(raw["global_step"]))


def start_fresh(cfg) -> str:
    """How to start over instead of resuming, for the way this run found its checkpoint."""
    return ("pass the ckpt_path of a run with these settings, or ckpt_path=null to start fresh"
            if cfg.get("ckpt_path") else "start fresh in another folder (hydra.run.dir=...) or here with resume=false")


def check_same_data(checkpoint_meta: dict, data_key: str, where: str, fresh: str) -> None:
    """The refusal of check_resume for a dataset that only exists once generated (called when the checkpoint is
    loaded, after the data)."""
    stored = checkpoint_meta.get("data_key")
    if stored is not None and stored != data_key:
        raise UserError(f"cannot resume from {where}: {DATA_KEY_LABEL}={stored!r} in the checkpoint, {data_key!r} "
                        f"in this run; {fresh}")


def keep_earlier_curves(loggers) -> None:
    """Before a resumed run's loggers open: Lightning's CSVLogger deletes the metrics.csv it finds in its folder, so
    the earlier part of the curve moves aside to metrics.<n>.csv (readers join the segments in order)."""
    from lightning.pytorch.loggers import CSVLogger

    for lg in loggers:
        current = Path(lg.log_dir) / "metrics.csv" if isinstance(lg, CSVLogger) else None
        if current is not None and current.is_file():
            n = len(list(current.parent.glob("metrics.*.csv")))
            current.rename(current.with_name(f"metrics.{n}.csv"))


def earlier_wall_s(out_dir: Path) -> float:
    """Training wall time already spent in this folder: a finished run's metrics.json when the run is extended
    (resumed to a larger max_steps); 0 for a fresh run or one interrupted before its first metrics.json."""
    path = Path(out_dir) / "metrics.json"
    if not path.is_file():
        return 0.0
    return float(json.loads(path.read_text()).get("train/wall_s", 0.0))
