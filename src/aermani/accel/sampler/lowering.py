"""What every lowering of the fast sampler shares (dense_core.py, taps_core.py), all exact rewrites of the
reference loop (models.diffusion.reference_loop):
- Per-step scheduler constants are plain floats: without clipping one update is
      H^{k-1} = A_k H^k + B_k eps + sigma_k z      (DDPM posterior mean + fixed_small std, or DDIM eta=0),
  the same algebra as diffusers' DDPMScheduler.step / DDIMScheduler.step.
- The condition embedding (and the encoder) runs once per control step; the cores tabulate the timestep part of
  FiLM at construction, so a denoising step holds no embedding MLPs and no FiLM linears.
- Noise comes in one tensor (n_noise, B, S, h_dim) in the reference loop's draw order (see noise_index).
"""

from __future__ import annotations

from typing import List

import torch
import torch.nn.functional as F
from torch import nn


def step_constants(scheduler) -> dict:
    """Per inference step i (timestep t_i): x0 = p x + q eps; x_prev = c0 x0 + c1 x + ce eps + sigma z.
    Computed in float64 from the scheduler's float32 alphas_cumprod, with diffusers' formulas."""
    from diffusers import DDIMScheduler, DDPMScheduler

    ac = scheduler.alphas_cumprod.double()
    ts = [int(t) for t in scheduler.timesteps]
    K = scheduler.config.num_train_timesteps
    out = {k: [] for k in ("t", "p", "q", "c0", "c1", "ce", "sigma")}
    for i, t in enumerate(ts):
        if isinstance(scheduler, DDPMScheduler):
            prev = ts[i + 1] if i + 1 < len(ts) else -1
            ab_prev = ac[prev] if prev >= 0 else torch.tensor(1.0, dtype=torch.float64)
        elif isinstance(scheduler, DDIMScheduler):
            prev = t - K // scheduler.num_inference_steps
            ab_prev = ac[prev] if prev >= 0 else scheduler.final_alpha_cumprod.double()
        else:
            raise ValueError(f"unsupported scheduler {type(scheduler).__name__}; use DDPMScheduler or DDIMScheduler")
        ab = ac[t]
        p, q = 1.0 / ab.sqrt(), -(1.0 - ab).sqrt() / ab.sqrt()
        if isinstance(scheduler, DDPMScheduler):
            if scheduler.config.variance_type != "fixed_small":
                raise ValueError("only variance_type='fixed_small' is supported, "
                                 f"got {scheduler.config.variance_type!r}")
            alpha, beta = ab / ab_prev, 1.0 - ab / ab_prev
            c0, c1, ce = ab_prev.sqrt() * beta / (1.0 - ab), alpha.sqrt() * (1.0 - ab_prev) / (1.0 - ab), 0.0
            var = ((1.0 - ab_prev) / (1.0 - ab) * beta).clamp_min(1e-20)
            sigma = var.sqrt() if t > 0 else 0.0
        else:  # DDIM, eta = 0: deterministic
            c0, c1, ce, sigma = ab_prev.sqrt(), 0.0, (1.0 - ab_prev).sqrt(), 0.0
        for k, v in zip(out, (t, p, q, c0, c1, ce, sigma)):
            out[k].append(float(v))
    out["clip"] = float(scheduler.config.clip_sample_range) if scheduler.config.clip_sample else 0.0
    out["noisy"] = isinstance(scheduler, DDPMScheduler)
    return out



def f32(t):
    return t.detach().to(torch.float32).contiguous()


class CoreBase(nn.Module):
    """What every lowering shares: scheduler constants, noise bookkeeping, the encoder and condition MLP."""

    # TorchScript cannot infer the type of the empty lists of a model without an encoder; the declaration must be
    # a type, not the string that `from __future__ import annotations` makes of a class-body annotation
    __annotations__ = {name: List[torch.Tensor] for name in ("enc_w", "enc_b", "enc_gw", "enc_gb")}

    def __init__(self, model):
        super().__init__()
        model = model.eval()
        spec, unet = model.spec, model.denoiser
        self.S, self.h_dim, self.L1, self.frame_dim = spec.horizon, spec.h_dim, spec.history + 1, spec.frame_dim
        sc = step_constants(model.scheduler)
        self.timesteps = sc["t"]
        self.n_steps = len(sc["t"])
        self.noisy = bool(sc["noisy"])
        self.clip = float(sc["clip"])
        idx = [i for i, t in enumerate(sc["t"]) if sc["noisy"] and t > 0]
        self.n_noise = 1 + len(idx)
        noise_index = [0] * self.n_steps  # index into noise[1:] (+ a trailing zero row)
        for j, i in enumerate(idx):
            noise_index[i] = j
        for i in range(self.n_steps):
            if i not in idx:
                noise_index[i] = len(idx)
        self.register_buffer("noise_index", torch.tensor(noise_index, dtype=torch.long))
        self.A = [sc["c0"][i] * sc["p"][i] + sc["c1"][i] for i in range(self.n_steps)]
        self.Bc = [sc["c0"][i] * sc["q"][i] + sc["ce"][i] for i in range(self.n_steps)]
        self.p, self.q, self.c0, self.c1, self.ce = sc["p"], sc["q"], sc["c0"], sc["c1"], sc["ce"]
        self.need_eps = any(abs(v) > 0.0 for v in self.ce)
        self.register_buffer("sigma", torch.tensor(sc["sigma"], dtype=torch.float32))
        self.gn_eps = float(unet.final.norm.eps)

        # encoder (once per control step), plain conv weights
        enc = model.encoder
        self.has_encoder = enc is not None
        self.enc_dil = list(enc.dilations) if enc is not None else [1]
        self.enc_k = enc.kernel_size if enc is not None else 1
        self.enc_groups = enc.norms[0].num_groups if enc is not None else 1
        self.enc_mean = enc is not None and enc.pool == "mean"
        self.enc_w = [f32(c.weight) for c in enc.convs] if enc is not None else []
        self.enc_b = [f32(c.bias) for c in enc.convs] if enc is not None else []
        self.enc_gw = [f32(n.weight) for n in enc.norms] if enc is not None else []
        self.enc_gb = [f32(n.bias) for n in enc.norms] if enc is not None else []
        self.enc_pw = f32(enc.proj.weight) if enc is not None else torch.zeros(0)
        self.enc_pb = f32(enc.proj.bias) if enc is not None else torch.zeros(0)
        self.cm = [f32(m) for m in (unet.cond_mlp[0].weight, unet.cond_mlp[0].bias,
                                      unet.cond_mlp[2].weight, unet.cond_mlp[2].bias)]

    def condition_features(self, last_frame: torch.Tensor, pooled: torch.Tensor | None) -> torch.Tensor:
        """mish(cond_mlp([last frame, r_t])) (B, cond_dim); pooled: the encoder's pooled features or None."""
        cond = last_frame
        if pooled is not None:
            cond = torch.cat([cond, torch.addmm(self.enc_pb, pooled, self.enc_pw.t())], dim=1)
        c = F.mish(torch.addmm(self.cm[1], cond, self.cm[0].t()))
        return F.mish(torch.addmm(self.cm[3], c, self.cm[2].t()))

    def encode(self, frames: torch.Tensor) -> torch.Tensor:
        """Condition features of frames (B, L+1, F), the encoder's convs run as convs."""
        if not self.has_encoder:
            return self.condition_features(frames[:, -1], None)
        h = frames.transpose(1, 2)
        for j in range(len(self.enc_w)):
            d = self.enc_dil[j]
            h = F.pad(h, [(self.enc_k - 1) * d, 0])
            h = torch.conv1d(h, self.enc_w[j], self.enc_b[j], 1, 0, d)
            h = torch.tanh(torch.group_norm(h, self.enc_groups, self.enc_gw[j], self.enc_gb[j], self.gn_eps))
        return self.condition_features(frames[:, -1], h.mean(-1) if self.enc_mean else h[:, :, -1])

