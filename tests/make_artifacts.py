"""Write the frozen tiny artifacts of tests/data/artifacts/ and what they predict (expected.json there).

    python tests/make_artifacts.py

Rerun it only when a model joins the registry (to give it its artifact: the others come out the same) or when the
artifact format changes on purpose, with a reader kept for the files written before it (then keep the old frozen
files beside the new ones). Never rerun it to make tests/test_frozen_artifacts.py pass: a failure there says that the
artifacts users already have no longer load, or no longer predict what they did.

One artifact per model of the registry at a tiny config, in the folder format training writes (config.json +
model.safetensors), and regime_diffusion once more as the torch file runs wrote before it (predictor.pt). Weights are
seeded and moved off their initialization (no zero-initialized layer hides a swapped weight); closed-form models and
the GP's inducing points are fitted on synthetic windows. expected.json holds the fixed input frames (physical), the
float64 reference of each artifact's prediction on them (the point estimate; for the diffusion models the mean of
DRAWS draws from SEED) and the float32 error the package's own path had then (the bound's scale,
tests/reference64.py).
"""

from __future__ import annotations

import io
import json
import sys
from pathlib import Path

import numpy as np
import torch

from aermani.atomic_files import atomic_write, write_text
from aermani.conventions import DATA_SCHEMA
from aermani.data.normalization import Normalizer
from aermani.models.base import WindowSpec, build_model
from aermani.runtime.artifact import Artifact, artifact_dict
from aermani.vehicle import arm_vehicle

import reference64

OUT = Path(__file__).resolve().parent / "data" / "artifacts"
ARM = arm_vehicle()
SPEC = WindowSpec(history=4, horizon=4, **ARM.window_dims())
CONFIGS = {
    "regime_diffusion": {"down_dims": [8, 16], "cond_dim": 16, "time_dim": 8, "embed_dim": 4, "encoder_channels": 8},
    "diffusion": {"down_dims": [8, 16], "cond_dim": 16, "time_dim": 8},
    "mlp": {"hidden": [16, 16]},
    "gp": {"num_inducing": 8},
    "gpt2": {"n_layer": 1, "n_embd": 16, "n_head": 2},
    "linear": {"inputs": "window"},
    "sysid": {"degree": 2},
}
TORCH_FILE = "regime_diffusion"  # also written as <name>.pt, the torch file runs wrote before the folder
SEED, DRAWS, BATCH = 0, 3, 2
POINT_STEPS = 4  # the bound's floor for a point estimate: a few chained roundings (the diffusion models': K)
META = {"schema": DATA_SCHEMA, "vehicle": ARM.as_dict(), "data_key": "frozen-test-artifact", "trained_steps": 1,
        "prepared": True}


def normalizer() -> Normalizer:
    rng = np.random.default_rng(0)
    return Normalizer(rng.normal(size=SPEC.frame_dim), rng.uniform(0.5, 2, SPEC.frame_dim),
                      rng.normal(size=SPEC.h_dim), rng.uniform(0.5, 2, SPEC.h_dim))


def build(name: str) -> Artifact:
    torch.manual_seed(0)
    model = build_model(name, SPEC, **CONFIGS[name])
    g = torch.Generator().manual_seed(1)
    frames = torch.randn(64, SPEC.history + 1, SPEC.frame_dim, generator=g)
    H = (torch.tanh(frames[:, -1:, :SPEC.h_dim]) + 0.1 * torch.randn(64, SPEC.horizon, SPEC.h_dim, generator=g))
    model.prepare(frames, H, num_train=64)
    if model.trainable:
        model.loss(frames, H)  # initializes lazy state (the GP's q(u)), as training does
        with torch.no_grad():
            for p in model.parameters():
                p.add_(0.1 * torch.randn(p.shape, generator=g))
    return Artifact(model.eval(), normalizer(), SPEC, dict(META))


def frames() -> torch.Tensor:
    """The fixed input: physical frames (BATCH, L+1, F) around the normalizer's statistics."""
    norm = normalizer()
    z = torch.randn(BATCH, SPEC.history + 1, SPEC.frame_dim, generator=torch.Generator().manual_seed(2))
    return norm.frame_mean + norm.frame_std * z


@torch.no_grad()
def prediction(art: Artifact, physical: torch.Tensor, dtype=torch.float32) -> torch.Tensor:
    """Physical H (BATCH, S, D) for physical frames: float32 through the package's own path (model.predict, or the
    mean of DRAWS draws of model.sample from SEED), float64 through tests/reference64.py's same computation."""
    n = art.normalizer
    mean, std, h_mean, h_std = (t.to(dtype) for t in (n.frame_mean, n.frame_std, n.h_mean, n.h_std))
    f = (physical.to(dtype) - mean) / std
    if not art.model.is_diffusion:
        h = art.model.predict(f) if dtype == torch.float32 else reference64.predict(art.model, f, dtype)
    elif dtype == torch.float32:
        h = art.model.sample(f, DRAWS, torch.Generator().manual_seed(SEED)).mean(0)
    else:
        h = reference64.reverse_process(art.model, f, DRAWS, SEED, dtype).mean(0)
    return h * h_std + h_mean


def steps(art: Artifact) -> int:
    return len(art.model.scheduler.timesteps) if art.model.is_diffusion else POINT_STEPS


def main() -> int:
    torch.set_num_threads(1)  # one summation order for the fits and power iterations
    x = frames()
    expected = {"frames": x.tolist(), "seed": SEED, "draws": DRAWS, "artifacts": {}}
    for name in CONFIGS:
        art = build(name)
        paths = [art.save_pretrained(OUT / name).name]
        if name == TORCH_FILE:
            buf = io.BytesIO()  # torch names the archive after the file: a buffer keeps the bytes the same
            torch.save(artifact_dict(art.model, art.normalizer, art.spec, art.meta), buf)
            with atomic_write(OUT / f"{name}.pt") as tmp:
                tmp.write_bytes(buf.getvalue())
            paths.append(f"{name}.pt")
        ref64, got32 = prediction(art, x, torch.float64), prediction(art, x)
        for path in paths:
            expected["artifacts"][path] = {"model_name": name, "h": ref64.tolist(), "steps": steps(art),
                                           "float32_error": float((got32.double() - ref64).abs().max())}
    write_text(OUT / "expected.json", json.dumps(expected, indent=1, sort_keys=True) + "\n")
    sizes = {p.name: sum(f.stat().st_size for f in p.rglob("*")) if p.is_dir() else p.stat().st_size
             for p in sorted(OUT.iterdir())}
    print("\n".join(f"{k}: {v / 1024:.1f} KB" for k, v in sizes.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
