"""Export a trained diffusion residual model to one self-contained TorchScript file.

    python -m aermani.runtime.export <checkpoint> <out.pt>      (console script: aermani-export)

The file holds the encoder, the dense-lowered denoiser, the sampler constants and the normalizer, and is
loaded with plain ``torch.jit.load`` (no aermani needed):

    m = torch.jit.load("out.pt")
    noise = torch.randn(m.n_noise, B, m.horizon, m.h_dim)      # H^K and the per-step draws
    H = m(frames, noise, 1)   # frames (B, L+1, 24) physical -> H (B, S, 8) physical; 1 = H^1, 0 = H^0
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch
from torch import nn

from aermani.runtime.fast_diffusion import _FastCore

DIFFUSION_MODELS = ("regime_diffusion", "diffusion")


class ExportedDiffusion(nn.Module):
    """Physical frames + explicit noise -> physical H; TorchScript-able."""

    def __init__(self, model, normalizer, meta_json: str = "{}"):
        super().__init__()
        self.core = _FastCore(model).eval()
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


def export_artifact(artifact, out) -> Path:
    """Check the artifact, script the exported module and write it to `out`."""
    name = getattr(artifact.model, "name", type(artifact.model).__name__)
    if name not in DIFFUSION_MODELS:
        raise ValueError(f"export supports the diffusion models {DIFFUSION_MODELS}, got model {name!r}")
    steps = int(artifact.meta.get("trained_steps", 0) or 0)
    if steps <= 0:
        raise ValueError(f"checkpoint is untrained (meta trained_steps={artifact.meta.get('trained_steps')!r}); "
                         "export a checkpoint written after training")
    meta = {"model_name": name, "model_config": artifact.model.config, "spec": artifact.spec.as_dict(),
            "trained_steps": steps}
    module = ExportedDiffusion(artifact.model.eval(), artifact.normalizer, json.dumps(meta))
    scripted = torch.jit.script(module)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    scripted.save(str(out))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="aermani-export", description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint", help="Lightning .ckpt or standalone predictor .pt written by aermani training")
    ap.add_argument("out", help="output TorchScript file")
    args = ap.parse_args(argv)
    from aermani.runtime.artifact import load_artifact

    try:
        art = load_artifact(args.checkpoint)
        out = export_artifact(art, args.out)
    except (ValueError, FileNotFoundError) as e:
        print(f"aermani-export: error: {e}", file=sys.stderr)
        return 2
    # round-trip check: the saved file reproduces the package's fast sampler
    m = torch.jit.load(str(out))
    B = 2
    frames = art.normalizer.frame_mean + art.normalizer.frame_std * torch.randn(B, art.spec.history + 1,
                                                                              art.spec.frame_dim)
    noise = torch.randn(m.n_noise, B, art.spec.horizon, art.spec.h_dim)
    with torch.inference_mode():
        ref = art.normalizer.denormalize_h(art.model.fast_sampler(batch=B)(
            art.normalizer.normalize_frames(frames), noise=noise))
        got = m(frames, noise, 0)
    err = float((got - ref).abs().max() / ref.abs().max().clamp_min(1.0))
    print(f"exported {art.model.name} -> {out} (n_noise={m.n_noise}, steps={m.n_steps}, rel err {err:.2e})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
