"""Export a trained residual model (any of the zoo) to one self-contained TorchScript or ONNX file.

    python -m aermani.runtime.export <artifact> <out.pt | out.onnx> [--output-step 1]   (script: aermani-export)

<artifact> is a run's predictor folder, a predictor.pt or a Lightning .ckpt. The file holds the model, the normalizer
and (in meta_json) the vehicle whose chi it reads; frames and H are physical, D = 6+n. A ``.pt`` file is loaded with
plain ``torch.jit.load`` (no aermani needed):

    m = torch.jit.load("out.pt")
    H = m(frames)             # mlp, gpt2, linear, sysid, gp: frames (B, L+1, 3 D) -> point estimate H (B, S, D)
    noise = torch.randn(m.n_noise, B, m.horizon, m.h_dim)      # diffusion: H^K and the per-step draws
    H = m(frames, noise, 1)   # diffusion: -> a draw of H (B, S, D); 1 = H^1 (Algorithm 1), 0 = H^0

A ``.onnx`` file needs only onnxruntime (e.g. on a Jetson); the batch is free, a diffusion model's output step is
fixed at export, and the sizes are in the model's metadata (horizon, history, h_dim, model_name, meta_json;
diffusion: n_noise, output_step):

    s = onnxruntime.InferenceSession("out.onnx")
    H = s.run(None, {"frames": frames})[0]                     # point models
    H = s.run(None, {"frames": frames, "noise": noise})[0]     # diffusion; float32 numpy arrays as above

The point models export their predict() (the GP: its predictive mean, without the predictive std); the diffusion
models their reverse process with the noise as an input.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

import torch

from aermani.accel.sampler import FastDiffusionSampler
from aermani.atomic_files import atomic_write
from aermani.runtime.exported import ExportedDiffusion, ExportedPoint, TracedPoint

EXAMPLE_BATCH = 2  # the batch traced; the files take any


def _check_trained(artifact, name: str) -> int:
    """The artifact's trained_steps; refuses one that was never trained (or, closed-form, never fitted)."""
    meta = artifact.meta
    steps = int(meta.get("trained_steps", 0) or 0)
    if getattr(artifact.model, "trainable", True):
        if steps <= 0:
            raise ValueError(f"checkpoint is untrained (meta trained_steps={meta.get('trained_steps')!r}); export a "
                             "checkpoint written after training")
    elif not meta.get("prepared"):
        raise ValueError(f"checkpoint of {name!r} is not fitted (meta prepared={meta.get('prepared')!r}; it is fitted "
                         "in closed form when training starts); export a checkpoint written after training")
    return steps


def _example_frames(artifact) -> torch.Tensor:
    spec = artifact.spec
    return artifact.normalizer.frame_mean.float().expand(EXAMPLE_BATCH, spec.history + 1, spec.frame_dim).clone()


def _refused_trace(name: str, e: Exception) -> ValueError:
    why = str(e).strip().splitlines()[0][:200] if str(e).strip() else type(e).__name__
    return ValueError(f"model {name!r} cannot be exported: tracing its predict() failed ({why})")


def export_artifact(artifact, out, output_step: int | None = None) -> Path:
    """Check the artifact and write the exported module to `out` (.onnx: ONNX, else TorchScript). output_step:
    diffusion only, the iterate an ONNX file returns (1 = H^1, the default; 0 = H^0); None for the other models.
    Written to a temporary file first: a failed export never replaces a good file."""
    model = artifact.model.eval()
    name = getattr(model, "name", type(model).__name__)
    diffusion = bool(getattr(model, "is_diffusion", False))
    if getattr(model, "affine", False):
        raise ValueError(f"model {name!r} is control-affine (model.config.residual=affine): its H_hat_t = a + B tau_t "
                         "needs the command the controller solves for, and an export holds frames -> H_hat only; it "
                         "is not exported (fly it from the artifact)")
    if diffusion and output_step is None:
        output_step = 1
    if diffusion and output_step not in (0, 1):
        raise ValueError(f"output_step must be 0 (H^0) or 1 (H^1), got {output_step}")
    if not diffusion and output_step is not None:
        raise ValueError(f"output_step={output_step} is a diffusion-only option; model {name!r} exports its point "
                         "estimate (output_step=None)")
    steps = _check_trained(artifact, name)
    meta = {"model_name": name, "model_config": model.config, "spec": artifact.spec.as_dict(),
            "vehicle": artifact.vehicle.as_dict(), "trained_steps": steps}
    meta_json = json.dumps(meta)
    spec, frames = artifact.spec, _example_frames(artifact)
    info = dict(horizon=spec.horizon, history=spec.history, h_dim=spec.h_dim, model_name=name, meta_json=meta_json)
    if diffusion:
        module = ExportedDiffusion(model, artifact.normalizer, meta_json)
        inputs = {"frames": frames, "noise": torch.zeros(module.n_noise, EXAMPLE_BATCH, spec.horizon, spec.h_dim)}
        info.update(n_noise=module.n_noise, output_step=output_step)
    else:
        module = ExportedPoint(model, artifact.normalizer, meta_json).eval()
        inputs = {"frames": frames}
    out = Path(out)
    with atomic_write(out) as tmp, torch.no_grad():
        try:
            if not diffusion:
                module(frames)  # what the model caches in eval mode is built now: constants in the trace
            if out.suffix == ".onnx":
                from aermani.accel.sampler import FixedStep, to_onnx_bytes

                graph = FixedStep(module, output_step) if diffusion else module
                batch_axes = {"frames": 0, "noise": 1} if diffusion else {"frames": 0}
                tmp.write_bytes(to_onnx_bytes(graph, inputs, batch_axes, metadata=info))
            elif diffusion:
                torch.jit.script(module).save(str(tmp))
            else:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")  # TracerWarnings on the shape checks the trace fixes
                    traced = torch.jit.trace(module, (frames,), check_trace=False)
                torch.jit.script(TracedPoint(traced, module)).save(str(tmp))
        except (RuntimeError, TypeError) as e:
            if diffusion:
                raise
            raise _refused_trace(name, e) from None
    return out


def _roundtrip_error(art, out: Path, output_step: int | None) -> float:
    """Max error of the saved file against the package's predictor (the fast sampler for diffusion, predict() for
    the others), relative to max |H| (>= 1)."""
    B = 3
    frames = art.normalizer.frame_mean + art.normalizer.frame_std * torch.randn(B, art.spec.history + 1,
                                                                              art.spec.frame_dim)
    feeds = {"frames": frames}
    with torch.inference_mode():
        f = art.normalizer.normalize_frames(frames)
        if art.model.is_diffusion:
            sampler = FastDiffusionSampler(art.model, batch=B)
            feeds["noise"] = torch.randn(sampler.n_noise, B, art.spec.horizon, art.spec.h_dim)
            ref = art.normalizer.denormalize_h(sampler(f, noise=feeds["noise"], final_step=output_step))
        else:
            ref = art.normalizer.denormalize_h(art.model.predict(f))
        if out.suffix == ".onnx":
            import onnxruntime as ort

            sess = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
            got = torch.from_numpy(sess.run(None, {k: v.numpy() for k, v in feeds.items()})[0])
        else:
            step = [output_step] if art.model.is_diffusion else []
            got = torch.jit.load(str(out))(*feeds.values(), *step)
    return float((got - ref).abs().max() / ref.abs().max().clamp_min(1.0))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="aermani-export", description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint", help="a training run's predictor folder, a predictor.pt or a Lightning .ckpt")
    ap.add_argument("out", help="output file: .onnx for ONNX (onnxruntime), anything else for TorchScript")
    ap.add_argument("--output-step", type=int, default=None, choices=(0, 1),
                    help="diffusion, ONNX only: 1 = H^1 (Algorithm 1, default), 0 = H^0 (TorchScript takes it per "
                         "call)")
    args = ap.parse_args(argv)
    from aermani.runtime.artifact import load_artifact

    try:
        art = load_artifact(args.checkpoint)
        out = export_artifact(art, args.out, output_step=args.output_step)
    except (ValueError, FileNotFoundError, ImportError) as e:
        print(f"aermani-export: error: {e}", file=sys.stderr)
        return 2
    step = (args.output_step if args.output_step is not None else 1) if art.model.is_diffusion else None
    err = _roundtrip_error(art, out, step)
    what = (f"steps={len(art.model.scheduler.timesteps)}, output H^{step}" if art.model.is_diffusion
            else f"point estimate over S={art.spec.horizon}")
    print(f"exported {art.model.name} -> {out} ({what}, rel err {err:.2e})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
