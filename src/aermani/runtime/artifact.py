"""One checkpoint format from which any residual model is rebuilt with no config at hand.

An artifact is a plain dict (tensors, lists, numbers, strings):
    format      ARTIFACT_FORMAT
    model_name  key of aermani.models.base.MODEL_REGISTRY
    model_config the model's constructor arguments (model.config)
    spec        WindowSpec as a dict (L, S, frame and H widths)
    normalizer  Normalizer.to_dict() (training-set statistics)
    state_dict  weights to evaluate with (the EMA weights where the model uses EMA)
    meta        data schema, trained_steps, package version, ...
It is stored standalone (``predictor.pt`` in every run folder) and inside every Lightning checkpoint under
the key ``"aermani"``, so ``load_artifact`` accepts either file.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import torch

from aermani.data.normalization import Normalizer
from aermani.models.base import ResidualModel, WindowSpec, build_model

ARTIFACT_FORMAT = "aermani-predictor/1"
CHECKPOINT_KEY = "aermani"


@dataclass
class Artifact:
    model: ResidualModel
    normalizer: Normalizer
    spec: WindowSpec
    meta: dict

    @property
    def model_name(self) -> str:
        return self.model.name

    def check_compatible(self, spec: WindowSpec | None = None, schema: str | None = None) -> None:
        """Refuse data whose window shape or schema differs from what the model was trained on."""
        if schema is not None and self.meta.get("schema") != schema:
            raise ValueError(f"checkpoint data schema {self.meta.get('schema')!r} does not match the data's {schema!r}")
        if spec is None:
            return
        for field in ("history", "horizon", "frame_dim", "h_dim"):
            mine, theirs = getattr(self.spec, field), getattr(spec, field)
            if mine != theirs:
                raise ValueError(f"checkpoint {field}={mine} does not match the data's {field}={theirs}")


def artifact_dict(model: ResidualModel, normalizer: Normalizer, spec: WindowSpec, meta: dict) -> dict:
    return {
        "format": ARTIFACT_FORMAT,
        "model_name": model.name,
        "model_config": dict(model.config),
        "spec": spec.as_dict(),
        "normalizer": normalizer.to_dict(),
        "state_dict": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
        "meta": dict(meta),
    }


def save_artifact(path, model: ResidualModel, normalizer: Normalizer, spec: WindowSpec, meta: dict) -> Path:
    """Write atomically: a crash mid-write never leaves a partial file where a good one was."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        torch.save(artifact_dict(model, normalizer, spec, meta), tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def artifact_from_dict(d: dict) -> Artifact:
    if d.get("format") != ARTIFACT_FORMAT:
        raise ValueError(f"artifact format {d.get('format')!r} is not {ARTIFACT_FORMAT!r}")
    spec = WindowSpec(**d["spec"])
    model = build_model(d["model_name"], spec, **d["model_config"])
    # eval() first: a model may refresh internal state on the train->eval switch (mlp's spectral-norm
    # power iteration); the saved state must be what is evaluated.
    model.eval()
    model.load_state_dict(d["state_dict"])
    return Artifact(model, Normalizer.from_dict(d["normalizer"]).eval(), spec, dict(d["meta"]))


def load_artifact(path) -> Artifact:
    """Load a standalone artifact or a Lightning checkpoint written by aermani's training."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    try:
        # Lightning checkpoints carry optimizer and loop state besides our plain artifact dict.
        raw = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # corrupt, truncated or not a torch file
        raise ValueError(f"checkpoint {path} is not readable ({type(exc).__name__}: {exc})") from None
    if not isinstance(raw, dict):
        raise ValueError(f"checkpoint {path} holds a {type(raw).__name__}, not an aermani artifact")
    d = raw.get(CHECKPOINT_KEY, raw)
    if not isinstance(d, dict) or "format" not in d:
        raise ValueError(f"checkpoint {path} has no aermani artifact (key {CHECKPOINT_KEY!r})")
    return artifact_from_dict(d)
