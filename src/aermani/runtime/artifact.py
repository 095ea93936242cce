"""One artifact format from which any residual model is rebuilt with no config at hand.

An artifact is a plain dict (tensors, lists, numbers, strings):
    format      ARTIFACT_FORMAT
    model_name  key of aermani.models.base.MODEL_REGISTRY
    model_config the model's constructor arguments (model.config)
    spec        WindowSpec as a dict (L, S, frame and H widths)
    normalizer  Normalizer.to_dict() (training-set statistics)
    state_dict  weights to evaluate with (the EMA weights where the model uses EMA)
    meta        data schema, data key (the training set's content hash), vehicle (Vehicle.as_dict(); an
                artifact without one is the simulated arm's), trained_steps, package version, ...
    digest      sha256 over all of the above (runtime/artifact_integrity.py): a changed file is refused
It is stored in one of two containers with the same fields and digest:
    a folder    config.json + model.safetensors (runtime/pretrained.py): ``Artifact.save_pretrained(dir)``,
                ``save_artifact``; what training writes (``predictor/`` in every run folder)
    a torch file the dict under the key ``"aermani"`` of every Lightning checkpoint, or the dict itself
                (``predictor.pt``, what training wrote before the folder): read, no longer written standalone
``load_artifact`` accepts any of them, ``Artifact.from_pretrained(dir)`` the folder.

Loading runs no code from the file: JSON and safetensors hold only data, and ``torch.load(weights_only=True)``
unpickles only tensors and plain containers (dict, list, tuple, str, numbers), which is all a torch file holds;
anything else is refused before it is built.
"""

from __future__ import annotations

import pickle
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import torch

from aermani.data.normalization import Normalizer
from aermani.errors import MissingFileError, UserError
from aermani.models.base import MODEL_REGISTRY, ResidualModel, WindowSpec, build_model
from aermani.runtime.artifact_integrity import DIGEST_KEY, FIELD_TYPES, artifact_digest, check_integrity
from aermani.runtime.pretrained import read_pretrained, write_pretrained
from aermani.vehicle import Vehicle, arm_vehicle, vehicle_from_config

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

    @property
    def vehicle(self) -> Vehicle:
        return artifact_vehicle(self.meta)

    def save_pretrained(self, directory) -> Path:
        """Write this artifact as the folder `directory` (config.json + model.safetensors), atomically."""
        return save_artifact(directory, self.model, self.normalizer, self.spec, self.meta)

    @classmethod
    def from_pretrained(cls, directory) -> Artifact:
        """The artifact in the folder `directory` (written by save_pretrained or a training run's predictor/)."""
        return artifact_from_dict(read_pretrained(directory), f"artifact {directory}")

    def with_inference(self, inference: str | None = None, inference_steps: int | None = None) -> Artifact:
        """The same weights drawn by another reverse process (diffusion models): inference "ddpm" or "ddim",
        inference_steps in [1, K]; None keeps the checkpoint's. Training fixed K; only the sampler changes."""
        if inference is None and inference_steps is None:
            return self
        if not self.model.is_diffusion:
            raise UserError(f"inference={inference!r}, inference_steps={inference_steps!r}: diffusion-only "
                            f"options; model {self.model_name!r} takes null for both")
        config = dict(self.model.config)
        config.update({k: v for k, v in (("inference", inference), ("inference_steps", inference_steps))
                       if v is not None})
        try:
            model = build_model(self.model_name, self.spec, **config).eval()
        except ValueError as exc:
            raise UserError(str(exc)) from None
        model.load_state_dict(self.model.state_dict())
        return Artifact(model, self.normalizer, self.spec, self.meta)

    def check_compatible(self, spec: WindowSpec | None = None, schema: str | None = None,
                         vehicle: Vehicle | None = None) -> None:
        """Refuse data whose window shape, schema or vehicle differs from what the model was trained on."""
        if schema is not None and self.meta.get("schema") != schema:
            raise UserError(f"checkpoint data schema {self.meta.get('schema')!r} does not match the data's {schema!r}")
        if vehicle is not None and vehicle != self.vehicle:
            raise UserError(f"checkpoint vehicle {self.vehicle.name!r} (chi = {', '.join(self.vehicle.chi_names)}, "
                            f"Mbar {list(self.vehicle.mbar)}) does not match the data's {vehicle.name!r} "
                            f"(chi = {', '.join(vehicle.chi_names)}, Mbar {list(vehicle.mbar)})")
        if spec is None:
            return
        for field in ("history", "horizon", "frame_dim", "h_dim", "extra_dim"):
            mine, theirs = getattr(self.spec, field), getattr(spec, field)
            if mine != theirs:
                raise UserError(f"checkpoint {field}={mine} does not match the data's {field}={theirs}")


def artifact_vehicle(meta: dict) -> Vehicle:
    """The vehicle an artifact's meta records; one written before vehicles were recorded is the simulated arm's."""
    v = meta.get("vehicle")
    try:
        return arm_vehicle() if v is None else vehicle_from_config(v, "checkpoint meta 'vehicle'")
    except ValueError as exc:
        raise UserError(str(exc)) from None


def artifact_dict(model: ResidualModel, normalizer: Normalizer, spec: WindowSpec, meta: dict) -> dict:
    d = {
        "format": ARTIFACT_FORMAT,
        "model_name": model.name,
        "model_config": dict(model.config),
        "spec": spec.as_dict(),
        "normalizer": normalizer.to_dict(),
        "state_dict": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
        "meta": dict(meta),
    }
    d[DIGEST_KEY] = artifact_digest(d)
    return d


def save_artifact(directory, model: ResidualModel, normalizer: Normalizer, spec: WindowSpec, meta: dict) -> Path:
    """Write the artifact as the folder `directory` (config.json + model.safetensors) beside its target, then
    renamed onto it: a crash or a full disk mid-write never leaves a partial folder where a good one was."""
    return write_pretrained(directory, artifact_dict(model, normalizer, spec, meta))


def artifact_from_dict(d: dict, where: str = "artifact") -> Artifact:
    """The model, statistics and metadata of an artifact dict; `where` (the file) starts every refusal."""
    if d.get("format") != ARTIFACT_FORMAT:
        raise UserError(f"{where}: artifact format {d.get('format')!r} is not {ARTIFACT_FORMAT!r}")
    missing = [k for k in FIELD_TYPES if k not in d]
    if missing:
        raise UserError(f"{where}: artifact ({ARTIFACT_FORMAT}) lacks the field(s) {missing}: not written by aermani")
    if isinstance(d["model_name"], str) and d["model_name"] not in MODEL_REGISTRY:
        raise UserError(f"{where}: model_name {d['model_name']!r} is not a model of this version; allowed: "
                        f"{sorted(MODEL_REGISTRY)}")
    check_integrity(d, where)
    try:
        spec = WindowSpec(**d["spec"])
    except (TypeError, ValueError) as exc:
        raise UserError(f"{where}: its window spec {d['spec']!r} is not one ({_first_line(exc)})") from None
    widths = {"frame_mean": spec.frame_dim, "frame_std": spec.frame_dim, "h_mean": spec.h_dim, "h_std": spec.h_dim}
    for key, n in widths.items():
        if len(d["normalizer"][key]) != n:
            raise UserError(f"{where}: normalizer {key} has {len(d['normalizer'][key])} entries; its window spec "
                            f"needs {n} (frame_dim={spec.frame_dim}, h_dim={spec.h_dim})")
    vehicle = artifact_vehicle(d["meta"])
    if vehicle.window_dims() != {"frame_dim": spec.frame_dim - spec.extra_dim, "h_dim": spec.h_dim}:
        raise UserError(f"{where}: artifact spec frame_dim={spec.frame_dim}, h_dim={spec.h_dim} does not fit its "
                        f"vehicle {vehicle.name!r} ({vehicle.window_dims()})")
    try:
        model = build_model(d["model_name"], spec, **d["model_config"])
    except (TypeError, ValueError, KeyError) as exc:
        raise UserError(f"{where}: cannot rebuild its model {d['model_name']!r} from the config it holds "
                        f"({_first_line(exc)})") from None
    # eval() first: a model may refresh internal state on the train->eval switch (mlp's spectral-norm
    # power iteration); the saved state must be what is evaluated.
    model.eval()
    try:
        model.load_state_dict(d["state_dict"])
    except RuntimeError as exc:  # missing, unexpected or wrongly shaped weights
        found = [ln.strip() for ln in str(exc).splitlines()[1:] if ln.strip()]
        raise UserError(f"{where}: its weights do not fit model {d['model_name']!r} with its config and window "
                        f"L={spec.history}, S={spec.horizon} ({found[0] if found else _first_line(exc)})") from None
    return Artifact(model, Normalizer.from_dict(d["normalizer"]).eval(), spec, dict(d["meta"]))


def read_checkpoint(path) -> dict:
    """The raw dict of a standalone artifact or a Lightning checkpoint, unpickled without running any code from
    the file; refuses (UserError) a missing, corrupt or foreign file, and one that would run code."""
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(f"checkpoint {path} does not exist (pass a run's predictor folder, a predictor.pt or "
                               "a .ckpt)")
    try:
        with warnings.catch_warnings():  # e.g. "pickle protocol 4": noise on stderr, the checks below decide
            warnings.simplefilter("ignore")
            raw = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:  # a global outside the tensor allowlist: loading it would run code
        found = re.search(r"Unsupported global: GLOBAL (\S+)", str(exc))
        what = f"it calls {found.group(1)}" if found else "it holds a non-tensor object"
        raise UserError(f"checkpoint {path} refused: loading it would run code ({what}); an aermani checkpoint "
                        "holds only tensors and plain containers, and nothing was executed") from None
    except Exception as exc:  # corrupt, truncated or not a torch file
        raise UserError(f"checkpoint {path} is not a readable torch file: truncated, corrupt or another format "
                        f"({type(exc).__name__}: {_first_line(exc)})") from None
    if not isinstance(raw, dict):
        raise UserError(f"checkpoint {path} holds a {type(raw).__name__}, not an aermani artifact")
    return raw


def artifact_entry(raw: dict, path) -> dict:
    """The artifact dict inside a checkpoint dict (a Lightning checkpoint keeps it under CHECKPOINT_KEY)."""
    d = raw.get(CHECKPOINT_KEY, raw)
    if not isinstance(d, dict) or "format" not in d:
        raise UserError(f"checkpoint {path} has no aermani artifact (key {CHECKPOINT_KEY!r})")
    return d


def load_artifact(path) -> Artifact:
    """Load an artifact folder (what training writes), a standalone predictor.pt or a Lightning checkpoint."""
    if Path(path).is_dir():
        return Artifact.from_pretrained(path)
    return artifact_from_dict(artifact_entry(read_checkpoint(path), path), f"checkpoint {path}")


def _first_line(exc: BaseException) -> str:
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    return lines[0][:200] if lines else type(exc).__name__
