"""aermani-export for the point models (mlp, gpt2, linear, sysid, gp): the ONNX and TorchScript files run without the
package and agree with the package's predictor within the float32 bound of a float64 reference (tests/reference64.py);
the diffusion models' export is tested in test_diffusion.py."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from aermani.data.normalization import Normalizer
from aermani.models.base import WindowSpec, build_model
from aermani.runtime.artifact import Artifact, load_artifact, save_artifact
from aermani.runtime.export import export_artifact, main as export_main
from aermani.vehicle import arm_vehicle

from reference64 import error_ratio, float32_bound, predict as predict64

ARM = arm_vehicle()
SPEC = WindowSpec(history=4, horizon=4, **ARM.window_dims())
POINT = {"mlp": {"hidden": [16, 16]}, "gpt2": {"n_layer": 2, "n_embd": 16, "n_head": 2},
         "gpt2_transformers": {"n_layer": 1, "n_embd": 16, "n_head": 2, "engine": "transformers"},
         "linear": {"inputs": "window"}, "sysid": {"degree": 2}, "gp": {"num_inducing": 8}}


def _fitted(key: str):
    """(artifact, its model) for POINT[key]: closed-form models fitted, the others through one objective evaluation
    (the GP's q(u)) and their weights moved off their initialization."""
    name = key.split("_")[0]
    torch.manual_seed(0)
    model = build_model(name, SPEC, **POINT[key])
    g = torch.Generator().manual_seed(1)
    frames = torch.randn(64, SPEC.history + 1, SPEC.frame_dim, generator=g)
    H = torch.tanh(frames[:, -1:, :8]).expand(-1, SPEC.horizon, -1) + 0.1 * torch.randn(64, SPEC.horizon, 8,
                                                                                            generator=g)
    model.prepare(frames, H, num_train=64)
    if model.trainable:
        model.loss(frames, H)
        with torch.no_grad():
            for p in model.parameters():
                p.add_(0.1 * torch.randn(p.shape, generator=g))
    model.eval()
    rng = np.random.default_rng(0)
    norm = Normalizer(rng.normal(size=SPEC.frame_dim), rng.uniform(0.5, 2, SPEC.frame_dim),
                      rng.normal(size=SPEC.h_dim), rng.uniform(0.5, 2, SPEC.h_dim))
    art = Artifact(model, norm, SPEC, {"trained_steps": 5, "prepared": True, "vehicle": ARM.as_dict()})
    return art, model


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """Every point model exported to both formats, then run in ONE fresh interpreter where aermani cannot be
    imported, on a batch other than the traced one."""
    base = tmp_path_factory.mktemp("export")
    frames = torch.randn(5, SPEC.history + 1, SPEC.frame_dim, generator=torch.Generator().manual_seed(7))
    runs, arts = {}, {}
    for key in POINT:
        art, model = _fitted(key)
        physical = art.normalizer.frame_mean + art.normalizer.frame_std * frames
        with torch.no_grad():
            before = model.predict(frames)
        runs[key] = {fmt: str(export_artifact(art, base / f"{key}{fmt}")) for fmt in (".onnx", ".pt")}
        with torch.no_grad():  # the package's model is untouched by the export (its spectral norm, its caches)
            assert torch.equal(model.predict(frames), before)
        arts[key] = (art, physical)
    torch.save({"frames": {k: p for k, (_, p) in arts.items()}, "runs": runs}, base / "io.pt")
    code = (
        "import sys, torch, onnxruntime as ort; sys.modules['aermani'] = None\n"
        f"io = torch.load({str(base / 'io.pt')!r}); out = {{}}\n"
        "for key, files in io['runs'].items():\n"
        "    x = io['frames'][key]\n"
        "    s = ort.InferenceSession(files['.onnx'], providers=['CPUExecutionProvider'])\n"
        "    m = torch.jit.load(files['.pt'])\n"
        "    out[key] = {'onnx': torch.from_numpy(s.run(None, {'frames': x.numpy()})[0]), 'torchscript': m(x),\n"
        "                'meta': s.get_modelmeta().custom_metadata_map, 'sizes': (m.horizon, m.history, m.h_dim),\n"
        "                'ts_meta': m.meta_json, 'inputs': [i.name for i in s.get_inputs()]}\n"
        f"torch.save(out, {str(base / 'out.pt')!r})\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=300)
    return arts, torch.load(base / "out.pt")


@pytest.mark.parametrize("key", sorted(POINT))
def test_point_export_agrees_with_the_package_within_the_float32_bound(exported, key):
    arts, out = exported
    (art, physical), got = arts[key], out[key]
    norm = art.normalizer
    f64 = (physical.double() - norm.frame_mean.double()) / norm.frame_std.double()
    ref64 = predict64(art.model, f64) * norm.h_std.double() + norm.h_mean.double()
    with torch.no_grad():  # the package's predictor, float32
        eager32 = norm.denormalize_h(art.model.predict(norm.normalize_frames(physical)))
    bound = float32_bound(ref64, eager32, steps=4)  # a few chained roundings of values of the output's size
    for fmt in ("onnx", "torchscript"):
        assert got[fmt].shape == (5, SPEC.horizon, SPEC.h_dim)
        assert error_ratio(got[fmt], ref64, bound) <= 1.0, (fmt, float((got[fmt].double() - ref64).abs().max()),
                                                            bound)
    assert got["inputs"] == ["frames"] and got["sizes"] == (SPEC.horizon, SPEC.history, SPEC.h_dim)
    meta = json.loads(got["meta"]["meta_json"])
    assert meta["model_name"] == key.split("_")[0] and meta["vehicle"] == ARM.as_dict()
    assert json.loads(got["ts_meta"]) == meta and got["meta"]["horizon"] == str(SPEC.horizon)


def test_export_refuses_what_it_cannot_write_in_one_line(tmp_path):
    art, model = _fitted("mlp")
    with pytest.raises(ValueError, match=r"output_step=1 is a diffusion-only option; model 'mlp' exports its point "
                                         r"estimate \(output_step=None\)"):
        export_artifact(art, tmp_path / "a.onnx", output_step=1)
    with pytest.raises(ValueError, match=r"checkpoint is untrained \(meta trained_steps=0\)"):
        export_artifact(Artifact(model, art.normalizer, SPEC, {"trained_steps": 0}), tmp_path / "a.onnx")
    linear, _ = _fitted("linear")
    with pytest.raises(ValueError, match=r"checkpoint of 'linear' is not fitted \(meta prepared=None; .*closed form"):
        export_artifact(Artifact(linear.model, linear.normalizer, SPEC, {"trained_steps": 0}), tmp_path / "a.onnx")

    class Untraceable(torch.nn.Module):  # predict() with an op ONNX has no form for
        name, is_diffusion, trainable, config, export_options, spec = "mlp", False, True, {}, {}, SPEC

        def predict(self, frames):
            return torch.linalg.cholesky(frames[:, :SPEC.horizon, :8].transpose(1, 2) @ frames[:, :SPEC.horizon, :8]
                                         + torch.eye(8))[:, :SPEC.horizon]

    odd = Artifact(model, art.normalizer, SPEC, {"trained_steps": 5})
    odd.model = Untraceable()
    with pytest.raises(ValueError) as e:
        export_artifact(odd, tmp_path / "odd.onnx")
    assert "\n" not in str(e.value) and "model 'mlp' cannot be exported: tracing its predict() failed (" in str(e.value)
    assert "cholesky" in str(e.value)
    assert not list(tmp_path.iterdir())  # nothing written, no temporary file left


def test_export_cli_on_a_saved_artifact_folder(tmp_path, capsys):
    art, _ = _fitted("gp")
    folder = save_artifact(tmp_path / "predictor", art.model, art.normalizer, SPEC, art.meta)
    assert export_main([str(folder), str(tmp_path / "gp.onnx")]) == 0
    line = capsys.readouterr().out.strip()
    assert line.startswith("exported gp -> ") and "point estimate over S=4" in line
    assert float(line.rsplit("rel err ", 1)[1].rstrip(")")) < 1e-5
    assert load_artifact(folder).model_name == "gp"
    assert export_main([str(folder), str(tmp_path / "x.onnx"), "--output-step", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "diffusion-only" in err[0] and not (tmp_path / "x.onnx").exists()
