"""The artifact folder (config.json + model.safetensors; runtime/pretrained.py): round trips, the torch-file
container it replaces, and every refusal as one line naming the file or value and what is allowed."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from aermani.conventions import DATA_SCHEMA
from aermani.data.normalization import Normalizer
from aermani.errors import UserError
from aermani.models.base import MODEL_REGISTRY, WindowSpec, build_model
from aermani.conventions import run_artifact
from aermani.runtime.artifact import Artifact, artifact_dict, load_artifact, save_artifact
from aermani.runtime.artifact_integrity import artifact_digest
from aermani.vehicle import arm_vehicle

ARM = arm_vehicle()
SPEC = WindowSpec(history=4, horizon=4, **ARM.window_dims())
SMALL = {"mlp": {"hidden": [8]}, "gp": {"num_inducing": 4}, "gpt2": {"n_layer": 1, "n_embd": 8, "n_head": 2},
         "regime_diffusion": {"down_dims": [8, 16], "embed_dim": 4, "encoder_channels": 8},
         "diffusion": {"down_dims": [8, 16]}, "sysid": {"degree": 1}}


def _parts(name: str):
    torch.manual_seed(0)
    model = build_model(name, SPEC, **SMALL.get(name, {}))
    frames, H = torch.randn(32, SPEC.history + 1, SPEC.frame_dim), torch.randn(32, SPEC.horizon, SPEC.h_dim)
    model.prepare(frames, H, num_train=32)
    if model.trainable:
        model.loss(frames, H)
    rng = np.random.default_rng(0)
    norm = Normalizer(rng.normal(size=SPEC.frame_dim), rng.uniform(0.5, 2, SPEC.frame_dim),
                      rng.normal(size=SPEC.h_dim), rng.uniform(0.5, 2, SPEC.h_dim))
    return model.eval(), norm, SPEC, {"schema": DATA_SCHEMA, "trained_steps": 1, "vehicle": ARM.as_dict()}


def _predict(art_or_model, frames):
    model = art_or_model.model if isinstance(art_or_model, Artifact) else art_or_model
    with torch.no_grad():
        return model.predict(frames, torch.Generator().manual_seed(3))


FRAMES = torch.randn(3, SPEC.history + 1, SPEC.frame_dim, generator=torch.Generator().manual_seed(2))


@pytest.mark.parametrize("name", sorted(MODEL_REGISTRY))
def test_folder_round_trip_is_exact_and_plain_data(tmp_path, name):
    parts = _parts(name)
    folder = save_artifact(tmp_path / "predictor", *parts)
    assert sorted(p.name for p in folder.iterdir()) == ["config.json", "model.safetensors"]
    config = json.loads((folder / "config.json").read_text())  # strict JSON: no NaN, no pickled object
    assert config["model_name"] == name and config["spec"] == SPEC.as_dict()
    weights = load_file(str(folder / "model.safetensors"))  # readable by safetensors alone
    assert sorted(weights) == sorted(parts[0].state_dict())
    # the same fields and digest as the torch-file container of the same artifact
    assert config["digest"] == artifact_dict(*parts)["digest"]
    art = Artifact.from_pretrained(folder)
    assert torch.equal(_predict(art, FRAMES), _predict(parts[0], FRAMES))
    assert art.normalizer.to_dict() == parts[1].to_dict() and art.meta == parts[3]
    assert load_artifact(folder).model_name == name


def test_a_torch_file_loads_and_converts_to_the_same_folder(tmp_path):
    parts = _parts("gpt2")
    torch.save(artifact_dict(*parts), tmp_path / "predictor.pt")  # what training wrote before the folder
    old = load_artifact(tmp_path / "predictor.pt")
    folder = old.save_pretrained(tmp_path / "converted")
    assert torch.equal(_predict(Artifact.from_pretrained(folder), FRAMES), _predict(old, FRAMES))
    assert json.loads((folder / "config.json").read_text())["digest"] == artifact_dict(*parts)["digest"]
    # a run folder's artifact: the folder, or the predictor.pt of a run written before it
    assert run_artifact(tmp_path) == tmp_path / "predictor.pt"
    old.save_pretrained(tmp_path / "predictor")
    assert run_artifact(tmp_path) == tmp_path / "predictor"


def test_saving_again_replaces_the_whole_folder(tmp_path):
    folder = save_artifact(tmp_path / "predictor", *_parts("mlp"))
    (folder / "stale.txt").write_text("from before")
    save_artifact(folder, *_parts("linear"))
    assert sorted(p.name for p in folder.iterdir()) == ["config.json", "model.safetensors"]
    assert load_artifact(folder).model_name == "linear"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["predictor"]  # no temporary or old folder left


def test_a_failed_write_leaves_the_previous_folder(tmp_path, monkeypatch):
    from aermani.runtime import pretrained

    folder = save_artifact(tmp_path / "predictor", *_parts("mlp"))
    before = {p.name: p.read_bytes() for p in folder.iterdir()}

    def crash(*args, **kwargs):
        raise RuntimeError("killed mid-write")

    monkeypatch.setattr(pretrained, "save_file", crash)
    with pytest.raises(RuntimeError, match="killed mid-write"):
        save_artifact(folder, *_parts("linear"))
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["predictor"]


def _resealed(config: dict, state: dict) -> dict:
    """`config` with its digest recomputed over it and `state`: a file as another version of aermani (or a careful
    forger) writes it, which the digest alone does not refuse."""
    return {**config, "digest": artifact_digest({**config, "state_dict": state})}


def _write_config(folder, config: dict) -> None:
    (folder / "config.json").write_text(json.dumps(config))


def _config(folder) -> dict:
    return json.loads((folder / "config.json").read_text())


def _one_line(exc_info) -> str:
    msg = str(exc_info.value)
    assert "\n" not in msg, msg
    return msg


def test_every_refusal_is_one_line_naming_the_file_and_what_is_allowed(tmp_path):
    good = save_artifact(tmp_path / "good", *_parts("mlp"))
    state = load_file(str(good / "model.safetensors"))

    def folder_with(config=None, weights: bytes | None = None, name="bad"):
        f = tmp_path / name
        f.mkdir()
        if config is not None:
            _write_config(f, config)
        (f / "model.safetensors").write_bytes((good / "model.safetensors").read_bytes() if weights is None
                                              else weights)
        return f

    def refused(path, pattern):
        with pytest.raises(UserError) as e:
            load_artifact(path)
        msg = _one_line(e)
        assert path.name in msg and re.search(pattern, msg), (pattern, msg)

    refused(folder_with(None, name="no_config"), r"no_config/config.json does not exist: an artifact folder holds "
                                                  r"config.json and model.safetensors")
    nothing = tmp_path / "no_weights"
    nothing.mkdir()
    _write_config(nothing, _config(good))
    refused(nothing, r"no_weights/model.safetensors does not exist")
    bad = folder_with(name="not_json")
    (bad / "config.json").write_text("{'model_name': 'mlp'")
    refused(bad, r"not_json/config.json is not JSON")
    refused(folder_with([1, 2], name="a_list"), r"a_list/config.json holds a JSON list; allowed: an object with the "
                                                r"keys \['format'")
    refused(folder_with({k: v for k, v in _config(good).items() if k != "digest"}, name="no_digest"),
            r"no_digest/config.json lacks the key\(s\) \['digest'\]; allowed: exactly")
    refused(folder_with({**_config(good), "pickle": "x"}, name="extra_key"),
            r"extra_key/config.json has unknown key\(s\) \['pickle'\]")
    edited = _config(good)
    edited["spec"]["history"] = 5
    refused(folder_with(edited, name="edited"), r"edited: its metadata or weights were changed after it was written")
    refused(folder_with(_resealed({**_config(good), "model_name": "lstm"}, state), name="unknown_model"),
            r"unknown_model: model_name 'lstm' is not a model of this version; allowed: \[.*'mlp'")
    for field, value, pattern in (
            ("normalizer", "standardized", r"field 'normalizer' is a str; allowed: a JSON object"),
            ("meta", [1], r"field 'meta' is a list; allowed: a JSON object"),
            ("model_config", {"hidden": [8], "depth": 3}, r"cannot rebuild its model 'mlp' .*depth")):
        refused(folder_with(_resealed({**_config(good), field: value}, state), name=f"bad_{field}"), pattern)
    norm = _config(good)["normalizer"]
    for i, (value, pattern) in enumerate((
            (norm["h_std"][:3], r"normalizer h_std has 3 entries; its window spec needs 8"),
            (["x"] * 8, r"normalizer h_std is \['x'.*allowed: a list of numbers"),
            ([0.0] * 8, r"normalizer h_std\[0\] is 0.0; allowed: a finite number > 0"))):
        refused(folder_with(_resealed({**_config(good), "normalizer": {**norm, "h_std": value}}, state),
                            name=f"norm_{i}"), pattern)
    refused(folder_with(_config(good), weights=b"\x08\x00\x00\x00\x00\x00\x00\x00{}", name="truncated"),
            r"truncated/model.safetensors is not a readable safetensors file")
    with pytest.raises(UserError, match=r"x.pt: an artifact is saved as a folder .* without the torch suffix '.pt'"):
        save_artifact(tmp_path / "x.pt", *_parts("mlp"))
    assert not (tmp_path / "x.pt").exists()


def test_weights_that_would_run_code_are_refused_without_running(tmp_path):
    """A pickle payload in place of model.safetensors: safetensors reads data only, so it is refused, not run."""
    import pickle

    marker = tmp_path / "ran"

    class Payload:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    good = save_artifact(tmp_path / "predictor", *_parts("mlp"))
    (good / "model.safetensors").write_bytes(pickle.dumps({"w": Payload()}))
    with pytest.raises(UserError, match="model.safetensors is not a readable safetensors file"):
        load_artifact(good)
    assert not marker.exists()
