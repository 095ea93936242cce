"""Artifacts written once and kept (tests/data/artifacts/, by tests/make_artifacts.py, whose docstring says when it may
be rerun): every model of the registry in the folder format and one torch file as runs wrote before it. Each must
load and predict on the stored input what it predicted when written, so the format cannot drift unnoticed: the float64
reference to float64 rounding (weights, statistics and config as written), the package's float32 path within the
float32 bound of that reference (tests/reference64.py)."""

from __future__ import annotations

import json

import pytest
import torch

from aermani.models.base import MODEL_REGISTRY
from aermani.runtime.artifact import ARTIFACT_FORMAT, load_artifact, read_checkpoint
from aermani.runtime.pretrained import CONFIG_FILE

import make_artifacts
from reference64 import EPS32, SPREAD

FOLDER = make_artifacts.OUT
EXPECTED = json.loads((FOLDER / "expected.json").read_text())
FRAMES = torch.tensor(EXPECTED["frames"], dtype=torch.float32)


def test_every_model_of_the_registry_has_a_frozen_artifact_and_one_is_a_torch_file():
    models = {e["model_name"] for e in EXPECTED["artifacts"].values()}
    assert models == set(MODEL_REGISTRY)
    torch_files = [p for p in EXPECTED["artifacts"] if p.endswith(".pt")]
    assert len(torch_files) == 1
    assert read_checkpoint(FOLDER / torch_files[0])["format"] == ARTIFACT_FORMAT  # weights_only, no code run
    for path in EXPECTED["artifacts"]:
        if not path.endswith(".pt"):
            assert json.loads((FOLDER / path / CONFIG_FILE).read_text())["format"] == ARTIFACT_FORMAT
    assert max(p.stat().st_size for p in FOLDER.rglob("*") if p.is_file()) < 200_000


@pytest.mark.parametrize("path", sorted(EXPECTED["artifacts"]))
def test_a_frozen_artifact_predicts_what_it_predicted_when_written(path):
    e = EXPECTED["artifacts"][path]
    art = load_artifact(FOLDER / path)
    assert art.model_name == e["model_name"] and art.spec == make_artifacts.SPEC
    assert art.vehicle == make_artifacts.ARM and art.meta == make_artifacts.META
    stored = torch.tensor(e["h"], dtype=torch.float64)
    scale = max(1.0, float(stored.abs().max()))
    ref64 = make_artifacts.prediction(art, FRAMES, torch.float64)
    assert float((ref64 - stored).abs().max()) <= 1e-9 * scale
    got = make_artifacts.prediction(art, FRAMES)
    assert got.dtype == torch.float32 and got.shape == stored.shape
    bound = SPREAD * e["float32_error"] + e["steps"] * EPS32 * scale
    assert float((got.double() - stored).abs().max()) <= bound, (float((got.double() - stored).abs().max()), bound)
