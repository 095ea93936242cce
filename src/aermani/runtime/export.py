"""Export a trained diffusion residual model to one self-contained TorchScript or ONNX file.

    python -m aermani.runtime.export <checkpoint> <out.pt | out.onnx> [--output-step 1]   (script: aermani-export)

The file holds the encoder, the dense-lowered denoiser, the sampler constants, the normalizer and (in meta_json)
the vehicle whose chi it reads. A ``.pt`` file is loaded with plain ``torch.jit.load`` (no aermani needed):

    m = torch.jit.load("out.pt")
    noise = torch.randn(m.n_noise, B, m.horizon, m.h_dim)      # H^K and the per-step draws
    H = m(frames, noise, 1)   # frames (B, L+1, 3 D) physical -> H (B, S, D) physical (D = 6+n); 1 = H^1, 0 = H^0

A ``.onnx`` file needs only onnxruntime (e.g. on a Jetson); the output step is fixed at export, the batch is free,
and the sizes are in the model's metadata (n_noise, horizon, history, h_dim, output_step):

    s = onnxruntime.InferenceSession("out.onnx")
    H = s.run(None, {"frames": frames, "noise": noise})[0]     # float32 numpy arrays, same shapes as above
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch
from torch import nn

from aermani.atomic_files import atomic_write
from aermani.runtime.dense_core import DenseCore
from aermani.runtime.sampler import FastDiffusionSampler


class ExportedDiffusion(nn.Module):
    """Physical frames + explicit noise -> physical H; TorchScript-able."""

    def __init__(self, model, normalizer, meta_json: str = "{}"):
        super().__init__()
        self.core = DenseCore(model).eval()
        for k in ("frame_mean", "frame_std", "h_mean", "h_std"):
            self.register_buffer(k, getattr(normalizer, k).detach().float().clone())
        self.n_noise = int(self.core.n_noise)
        self.n_steps = int(self.core.n_steps)
        self.horizon = int(model.spec.horizon)
        self.history = int(model.spec.history)
        self.h_dim = int(model.spec.h_dim)
        self.model_name = str(model.name)
        self.meta_json = meta_json

    def forward(self, frames: torch.Tensor, noise: torch.Tensor, final_step: int = 0) -> torch.Tensor:
        if final_step < 0 or final_step > 1:
            raise ValueError("final_step must be 0 (H^0) or 1 (H^1)")
        if noise.dim() != 4 or noise.shape[0] != self.n_noise or noise.shape[1] != frames.shape[0]:
            raise ValueError("noise must have shape (n_noise, B, S, h_dim)")
        f = (frames - self.frame_mean) / self.frame_std
        return self.core(f, noise, final_step) * self.h_std + self.h_mean


def export_artifact(artifact, out, output_step: int = 1) -> Path:
    """Check the artifact and write the exported module to `out` (.onnx: ONNX with H^output_step, else TorchScript).
    Written to a temporary file first: a failed export never replaces a good file."""
    name = getattr(artifact.model, "name", type(artifact.model).__name__)
    if not getattr(artifact.model, "is_diffusion", False):
        raise ValueError(f"export supports the diffusion models (is_diffusion), got model {name!r}")
    steps = int(artifact.meta.get("trained_steps", 0) or 0)
    if steps <= 0:
        raise ValueError(f"checkpoint is untrained (meta trained_steps={artifact.meta.get('trained_steps')!r}); "
                         "export a checkpoint written after training")
    if output_step not in (0, 1):
        raise ValueError(f"output_step must be 0 (H^0) or 1 (H^1), got {output_step}")
    meta = {"model_name": name, "model_config": artifact.model.config, "spec": artifact.spec.as_dict(),
            "vehicle": artifact.vehicle.as_dict(), "trained_steps": steps}
    module = ExportedDiffusion(artifact.model.eval(), artifact.normalizer, json.dumps(meta))
    out = Path(out)
    with atomic_write(out) as tmp:
        if out.suffix == ".onnx":
            from aermani.runtime.backends.onnx_rt import to_onnx_bytes

            spec = artifact.spec
            frames = artifact.normalizer.frame_mean.float().expand(2, spec.history + 1, spec.frame_dim).clone()
            noise = torch.zeros(module.n_noise, 2, spec.horizon, spec.h_dim)
            info = dict(n_noise=module.n_noise, horizon=module.horizon, history=module.history, h_dim=module.h_dim,
                        output_step=output_step, meta_json=module.meta_json)
            tmp.write_bytes(to_onnx_bytes(module, output_step, frames, noise, dynamic_batch=True, metadata=info))
        else:
            torch.jit.script(module).save(str(tmp))
    return out


def _roundtrip_error(art, out: Path, output_step: int) -> float:
    """Max error of the saved file against the package's fast sampler, relative to max |H| (>= 1)."""
    B = 3
    frames = art.normalizer.frame_mean + art.normalizer.frame_std * torch.randn(B, art.spec.history + 1,
                                                                              art.spec.frame_dim)
    sampler = FastDiffusionSampler(art.model, batch=B)
    noise = torch.randn(sampler.n_noise, B, art.spec.horizon, art.spec.h_dim)
    with torch.inference_mode():
        ref = art.normalizer.denormalize_h(sampler(art.normalizer.normalize_frames(frames), noise=noise,
                                                   final_step=output_step))
        if out.suffix == ".onnx":
            import onnxruntime as ort

            sess = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
            got = torch.from_numpy(sess.run(None, {"frames": frames.numpy(), "noise": noise.numpy()})[0])
        else:
            got = torch.jit.load(str(out))(frames, noise, output_step)
    return float((got - ref).abs().max() / ref.abs().max().clamp_min(1.0))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="aermani-export", description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint", help="Lightning .ckpt or standalone predictor .pt written by aermani training")
    ap.add_argument("out", help="output file: .onnx for ONNX (onnxruntime), anything else for TorchScript")
    ap.add_argument("--output-step", type=int, default=1, choices=(0, 1),
                    help="ONNX only: 1 = H^1 (Algorithm 1, default), 0 = H^0 (TorchScript takes it per call)")
    args = ap.parse_args(argv)
    from aermani.runtime.artifact import load_artifact

    try:
        art = load_artifact(args.checkpoint)
        out = export_artifact(art, args.out, output_step=args.output_step)
    except (ValueError, FileNotFoundError, ImportError) as e:
        print(f"aermani-export: error: {e}", file=sys.stderr)
        return 2
    err = _roundtrip_error(art, out, args.output_step)
    print(f"exported {art.model.name} -> {out} (steps={len(art.model.scheduler.timesteps)}, "
          f"output H^{args.output_step}, rel err {err:.2e})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
