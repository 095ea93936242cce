"""Fast real-time reverse process for a trained RegimeDiffusion / StateDiffusion (no Lightning, no Hydra).

What makes it fast, all exact rewrites of the reference loop (models.diffusion.reference_loop):
- Per-step scheduler constants are plain floats: without clipping one update is
      H^{k-1} = A_k H^k + B_k eps + sigma_k z      (DDPM posterior mean + fixed_small std, or DDIM eta=0),
  the same algebra as diffusers' DDPMScheduler.step / DDIMScheduler.step.
- Timestep embeddings of all steps, and their FiLM part, are tabulated at construction; the condition
  embedding (and the encoder) runs once per control step and its FiLM part is added to the table once,
  so a denoising step holds no embedding MLPs and no FiLM linears.
- Short horizons make every convolution a small dense matrix on the channel-major flattened sequence
  (B, C*S): a Conv1d, a strided Conv1d or a ConvTranspose1d is one addmm, and linear maps in a row
  (downsample -> conv, upsample -> concat -> conv, the 1x1 skip) are multiplied together once here.
  GroupNorm works directly on (B, C*S): group g is a contiguous chunk, affine weights repeated per step.
  The output 1x1 conv is folded into the update: H^{k-1} = addmm(A_k H^k + zterm_k, h, B_k W_out).
- Noise is drawn into a preallocated buffer (same draw order as the reference loop), or injected.

backend: "eager" (Python loop over the module), "torchscript" (scripted + frozen), "compile" (torch.compile,
inductor; slow first call on CPU), "onnx" (the same core traced with the loop unrolled and run by ONNX Runtime,
runtime/onnx_backend.py), "native" (the tap lowering run by one C++ loop, runtime/native_core.py: the fastest,
built in seconds with the system C++ compiler). lowering: "dense" (this module's _FastCore) or "taps"
(runtime/taps_core.py: convolutions as tap GEMMs; for "compile" and "native", slow without fusion); None: the
backend's own (taps for native, dense otherwise).
All are checked against the reference.
"""

from __future__ import annotations

import copy

import torch
import torch.nn.functional as F
from torch import nn

BACKENDS = ("eager", "torchscript", "compile", "onnx", "native")
LOWERINGS = ("dense", "taps")  # taps: runtime/taps_core.py, for backends "compile", "native" (or "eager" to check it)
MAX_DENSE = 4096  # largest C*S for the dense lowering (a 4096^2 fp32 matrix is 64 MB)


# ----------------------------------------------------------------------------------------------
# scheduler constants
# ----------------------------------------------------------------------------------------------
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
                raise ValueError(f"only variance_type='fixed_small' is supported, got {scheduler.config.variance_type!r}")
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


# ----------------------------------------------------------------------------------------------
# dense lowering of the U-Net by probing its (affine) pieces with basis vectors, in float64
# ----------------------------------------------------------------------------------------------
def _affine(fn, n_in: int):
    """Affine map f(u) on flattened u (n_in,) -> (M (n_in, n_out), b (n_out,)) with f(u) = u @ M + b."""
    basis = torch.cat([torch.zeros(1, n_in, dtype=torch.float64), torch.eye(n_in, dtype=torch.float64)])
    y = fn(basis)
    return y[1:] - y[:1], y[0]


def _flat(fn, c: int, s: int):
    """Lift a (N, C, S) -> (N, C', S') module call to flattened channel-major vectors."""
    return lambda u: fn(u.view(-1, c, s)).reshape(u.shape[0], -1)


class _Block:
    """Dense form of one FiLM block: inputs (h [, skip]) -> [conv1 | residual]."""

    def __init__(self, mats, bias, c_out, s, res_is_input):
        self.mats, self.bias, self.c_out, self.s, self.res_is_input = mats, bias, c_out, s, res_is_input


def _lower_unet(unet, horizon: int):
    u = copy.deepcopy(unet).double().eval()
    blocks, plan = [], []  # plan: per block (pop_skip, push_skip_after)
    S, n_levels = horizon, len(u.down)
    pending = None  # a linear op (module, c, s) waiting to be composed into the next block's input
    c = u.h_dim

    def lower_block(b, c_in, s, pre, skip_c=0):
        """pre: optional (module, c, s) applied to h before the block; skip_c: channels of a concatenated skip."""
        co = b.c_out

        def head(x):  # conv1 and the residual path, stacked
            return torch.cat([b.block1.conv(x), b.skip(x)], dim=1)

        if skip_c:  # pre = upsample, then concat with the skip
            up, cu, su = pre
            nh, ns = cu * su, skip_c * s

            def f(v):
                hh, ss = v[:, :nh].view(-1, cu, su), v[:, nh:].view(-1, skip_c, s)
                return head(torch.cat([up(hh), ss], dim=1)).reshape(v.shape[0], -1)

            M, bias = _affine(f, nh + ns)
            return _Block([M[:nh], M[nh:]], bias, co, s, False)
        if pre is not None:
            mod, cp, sp = pre
            M, bias = _affine(lambda v: head(mod(v.view(-1, cp, sp))).reshape(v.shape[0], -1), cp * sp)
            return _Block([M], bias, co, s, False)
        if isinstance(b.skip, nn.Identity):  # residual is the block input itself: no identity matmul
            M, bias = _affine(_flat(b.block1.conv, c_in, s), c_in * s)
            return _Block([M], bias, co, s, True)
        M, bias = _affine(_flat(head, c_in, s), c_in * s)
        return _Block([M], bias, co, s, False)

    for i, level in enumerate(u.down):
        for b in level:
            blocks.append(lower_block(b, c, S, pending))
            plan.append((False, False))
            pending, c = None, b.c_out
        if i < n_levels - 1:
            plan[-1] = (False, True)
            pending = (u.downsample[i], c, S)
            S //= 2
    for b in u.mid:
        blocks.append(lower_block(b, c, S, pending))
        plan.append((False, False))
        pending, c = None, b.c_out
    skip_channels = [lvl[-1].c_out for lvl in u.down[:-1]]
    for up, level in zip(u.upsample, u.up):
        sc = skip_channels.pop()
        S *= 2
        for j, b in enumerate(level):
            if j == 0:
                blocks.append(lower_block(b, c, S, (up, c, S // 2), skip_c=sc))
                plan.append((True, False))
            else:
                blocks.append(lower_block(b, c, S, None))
                plan.append((False, False))
            c = b.c_out
    # second half of each block: conv2 (dense), GroupNorm affine repeated per position
    conv2, norms = [], []
    for blk, b in zip(blocks, u.blocks()):
        conv2.append(_affine(_flat(b.block2.conv, blk.c_out, blk.s), blk.c_out * blk.s))
        norms.append((b.block1.norm, b.block2.norm))
    final = _affine(_flat(u.final.conv, c, S), c * S)
    out = _affine(_flat(u.out, c, S), c * S)
    return blocks, plan, conv2, norms, final, out, c


# ----------------------------------------------------------------------------------------------
# the core: one control step = encoder + condition + FiLM table + the K-step loop
# ----------------------------------------------------------------------------------------------
def _f32(t):
    return t.detach().to(torch.float32).contiguous()


class _CoreBase(nn.Module):
    """What every lowering shares: scheduler constants, noise bookkeeping, the encoder and condition MLP."""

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
        self.enc_w = [_f32(c.weight) for c in enc.convs] if enc is not None else []
        self.enc_b = [_f32(c.bias) for c in enc.convs] if enc is not None else []
        self.enc_gw = [_f32(n.weight) for n in enc.norms] if enc is not None else []
        self.enc_gb = [_f32(n.bias) for n in enc.norms] if enc is not None else []
        self.enc_pw = _f32(enc.proj.weight) if enc is not None else torch.zeros(0)
        self.enc_pb = _f32(enc.proj.bias) if enc is not None else torch.zeros(0)
        self.cm = [_f32(m) for m in (unet.cond_mlp[0].weight, unet.cond_mlp[0].bias,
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


class _FastCore(_CoreBase):
    """The dense lowering: every convolution one matrix on the channel-major flattened sequence."""

    def __init__(self, model):
        super().__init__(model)
        spec, unet = model.spec, model.denoiser
        c_max = max(model.config["down_dims"]) * spec.horizon
        if c_max > MAX_DENSE:
            raise ValueError(f"fast sampler lowers convs to dense matrices: need max(down_dims)*S <= {MAX_DENSE}, "
                             f"got {c_max}")

        # dense U-Net
        blocks, plan, conv2, norms, final, out, c_last = _lower_unet(unet, spec.horizon)
        self.n_blocks = len(blocks)
        self.pop = [int(p[0]) for p in plan]
        self.push = [int(p[1]) for p in plan]
        self.res_in = [int(b.res_is_input) for b in blocks]
        self.width = [b.c_out * b.s for b in blocks]
        self.W_h = [_f32(b.mats[0]) for b in blocks]
        self.W_s = [_f32(b.mats[1]) if len(b.mats) > 1 else torch.zeros(0) for b in blocks]
        self.b_in = [_f32(b.bias) for b in blocks]
        self.W2 = [_f32(m) for m, _ in conv2]
        self.b2 = [_f32(v) for _, v in conv2]
        self.groups = [n1.num_groups for n1, _ in norms]
        rep = [b.s for b in blocks]
        self.g1w = [_f32(n1.weight.repeat_interleave(r)) for (n1, _), r in zip(norms, rep)]
        self.g1b = [_f32(n1.bias.repeat_interleave(r)) for (n1, _), r in zip(norms, rep)]
        self.g2w = [_f32(n2.weight.repeat_interleave(r)) for (_, n2), r in zip(norms, rep)]
        self.g2b = [_f32(n2.bias.repeat_interleave(r)) for (_, n2), r in zip(norms, rep)]
        self.Wf, self.bf = _f32(final[0]), _f32(final[1])
        self.final_groups = unet.final.norm.num_groups
        self.gfw = _f32(unet.final.norm.weight.repeat_interleave(spec.horizon))
        self.gfb = _f32(unet.final.norm.bias.repeat_interleave(spec.horizon))
        W_out, b_out = out
        self.W_out, self.b_out = _f32(W_out), _f32(b_out)
        self.W_out_k = [_f32(W_out * self.Bc[i]) for i in range(self.n_steps)]  # B_k folded in
        self.register_buffer("b_out_k", _f32(torch.stack([b_out * self.Bc[i] for i in range(self.n_steps)])))
        self.W_q_k = [_f32(W_out * self.q[i]) for i in range(self.n_steps)]  # clip path: q_k folded in
        self.qb_k = [_f32(b_out * self.q[i]) for i in range(self.n_steps)]

        # FiLM: k-part tabulated (scale gets its +1 here), condition part is one matmul per call
        ublocks = unet.blocks()
        with torch.no_grad():
            ks = torch.tensor(self.timesteps, dtype=torch.long)
            t_feat = unet.time_features(ks).double()
            tab, wc = [], []
            for b, r in zip(ublocks, rep):
                ft = t_feat @ b.film_t.weight.double().T + b.film_t.bias.double()
                ft[:, : b.c_out] += 1.0
                tab.append(ft.view(self.n_steps, 2, b.c_out).repeat_interleave(r, dim=2).reshape(self.n_steps, -1))
                wc.append(b.film_c.weight.double().view(2, b.c_out, -1).repeat_interleave(r, dim=1).reshape(
                    2 * b.c_out * r, -1))
        self.register_buffer("film_table", _f32(torch.cat(tab, dim=1)))  # (n_steps, F)
        self.film_wc = _f32(torch.cat(wc, dim=0).T)  # (cond_dim, F)
        self.film_off = [0]
        for w in self.width:
            self.film_off.append(self.film_off[-1] + 2 * w)

    def forward(self, frames: torch.Tensor, noise: torch.Tensor, final_step: int = 0) -> torch.Tensor:
        """frames (B, L+1, F) normalized; noise (n_noise, B, S, h_dim): noise[0] = H^K, noise[1:] the
        per-step draws in order. Returns H^final_step (B, S, h_dim), normalized."""
        B = frames.shape[0]
        film = self.film_table.unsqueeze(1) + torch.mm(self.encode(frames), self.film_wc).unsqueeze(0)  # (n, B, F)
        scales: list[list[torch.Tensor]] = []
        shifts: list[list[torch.Tensor]] = []
        for j in range(self.n_blocks):
            o, w = self.film_off[j], self.width[j]
            scales.append(film[:, :, o : o + w].unbind(0))
            shifts.append(film[:, :, o + w : o + 2 * w].unbind(0))
        z = noise.transpose(2, 3).reshape(noise.shape[0], B, self.h_dim * self.S)  # channel-major
        x = z[0]
        zrows = torch.cat([z[1:], torch.zeros_like(z[:1])], 0)[self.noise_index]
        zterm = zrows * self.sigma.view(-1, 1, 1)
        if self.clip == 0.0:  # fold B_k * b_out of the output conv into the per-step constant
            zterm = zterm + self.b_out_k.unsqueeze(1)
        zt = zterm.unbind(0)
        for i in range(self.n_steps - final_step):
            h = x
            skips: list[torch.Tensor] = []
            for j in range(self.n_blocks):
                if self.pop[j] == 1:
                    a = torch.addmm(torch.addmm(self.b_in[j], h, self.W_h[j]), skips.pop(), self.W_s[j])
                else:
                    a = torch.addmm(self.b_in[j], h, self.W_h[j])
                w = self.width[j]
                if self.res_in[j] == 1:
                    res = h
                else:
                    res = a[:, w:]
                    a = a[:, :w]
                a = F.mish(torch.group_norm(a, self.groups[j], self.g1w[j], self.g1b[j], self.gn_eps))
                a = torch.addcmul(shifts[j][i], a, scales[j][i])
                a = F.mish(torch.group_norm(torch.addmm(self.b2[j], a, self.W2[j]), self.groups[j],
                                            self.g2w[j], self.g2b[j], self.gn_eps))
                h = a + res
                if self.push[j] == 1:
                    skips.append(h)
            h = F.mish(torch.group_norm(torch.addmm(self.bf, h, self.Wf), self.final_groups, self.gfw, self.gfb,
                                        self.gn_eps))
            if self.clip > 0.0:  # x0 = clamp(p x + q eps) with eps = h W_out + b_out, q folded into W
                u = torch.addmm(torch.add(self.qb_k[i], x, alpha=self.p[i]), h, self.W_q_k[i])
                u = torch.clamp(u, -self.clip, self.clip)
                xn = torch.add(zt[i], x, alpha=self.c1[i]).add_(u, alpha=self.c0[i])
                if self.need_eps:  # DDIM: the unclipped eps enters the update too
                    xn.add_(torch.addmm(self.b_out, h, self.W_out), alpha=self.ce[i])
                x = xn
            else:
                x = torch.addmm(torch.add(zt[i], x, alpha=self.A[i]), h, self.W_out_k[i])
        return x.view(B, self.h_dim, self.S).transpose(1, 2).contiguous()


class FastDiffusionSampler:
    """sampler(frames, noise=None, generator=None, final_step=None) -> (B, S, h_dim), normalized units.

    frames (B, L+1, F) normalized with B == batch; noise (n_noise, B, S, h_dim) injects H^K and the per-step
    draws (see .n_noise); else they are drawn from `generator` into a preallocated buffer in the reference
    loop's order, so both paths give the same numbers for the same generator state."""

    def __init__(self, model, batch: int = 1, backend: str = "eager", final_step: int = 0,
                 onnx_threads: int | None = None, lowering: str | None = None):
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        if lowering is None:
            lowering = "taps" if backend == "native" else "dense"
        if lowering not in LOWERINGS:
            raise ValueError(f"lowering must be one of {LOWERINGS} or None, got {lowering!r}")
        if backend == "native" and lowering != "taps":
            raise ValueError(f"backend='native' runs the tap lowering: lowering must be 'taps' or None, got {lowering!r}")
        if lowering == "taps" and backend not in ("eager", "compile", "native"):
            raise ValueError(f"lowering='taps' needs backend 'compile' or 'native' (its speed is fusion) or 'eager', "
                             f"got backend={backend!r}")
        if final_step not in (0, 1):
            raise ValueError(f"final_step must be 0 (H^0) or 1 (H^1), got {final_step}")
        if int(batch) < 1:
            raise ValueError(f"batch must be >= 1, got {batch}")
        if backend == "native":
            from aermani.runtime.native_core import NativeCore

            self.core = NativeCore(model, batch)
        elif lowering == "taps":
            from aermani.runtime.taps_core import _TapsCore

            self.core = _TapsCore(model).eval()
        else:
            self.core = _FastCore(model).eval()
        if final_step >= self.core.n_steps:
            raise ValueError(f"final_step=1 needs at least 2 inference steps, have {self.core.n_steps}")
        self.batch, self.backend, self.final_step, self.lowering = int(batch), backend, final_step, lowering
        self.n_noise, self.n_steps = self.core.n_noise, self.core.n_steps
        self.noise = torch.zeros(self.n_noise, self.batch, self.core.S, self.core.h_dim)
        if backend == "torchscript":
            self._fn = torch.jit.optimize_for_inference(torch.jit.freeze(torch.jit.script(self.core)))
        elif backend == "compile":
            self._fn = torch.compile(self.core, dynamic=False, fullgraph=True)
        elif backend == "onnx":
            from aermani.runtime.onnx_backend import OnnxCore

            self._fn = OnnxCore(self.core, self.batch, threads=onnx_threads)
            self._fn.session(final_step)  # build now: the first control step must not pay for the export
        else:
            self._fn = self.core

    def __call__(self, frames, noise=None, generator=None, final_step: int | None = None):
        fs = self.final_step if final_step is None else final_step
        if tuple(frames.shape) != (self.batch, self.core.L1, frames.shape[-1]):
            raise ValueError(f"frames must have shape ({self.batch}, {self.core.L1}, F), got {tuple(frames.shape)}")
        if noise is None:  # the reference loop's draws (models.diffusion.reference_loop), in its order
            if self.noise[0].numel() % 16 == 0:  # torch fills normals in blocks of 16: one call = the draws in turn
                torch.randn(self.noise.shape, generator=generator, out=self.noise)
            else:
                for i in range(self.n_noise):
                    torch.randn(self.noise.shape[1:], generator=generator, out=self.noise[i])
            noise = self.noise
        elif tuple(noise.shape) != tuple(self.noise.shape):
            raise ValueError(f"noise must have shape {tuple(self.noise.shape)} (n_noise, B, S, h_dim), "
                             f"got {tuple(noise.shape)}")
        with torch.inference_mode():
            return self._fn(frames, noise, fs)
