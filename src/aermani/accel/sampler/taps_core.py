"""Tap lowering of the fast sampler's core (``lowering="taps"``): the one that wins under torch.compile.

The dense lowering (dense_core.DenseCore) turns every convolution into one matrix on the flattened
sequence; its matrices are 40% nonzero and 2.8 MB per denoising step, more than one core's L2, so a batch-1
step streams them from L3. Here activations stay position-major (B, S, C) and a convolution is
    Z = x.view(B*S_in, C_in) @ [W_0 | W_1 | ... | W_{k-1}]      (one GEMM, all taps side by side)
    y[s] = sum_j Z[in_j(s), tap j] + b                          (in_j(s) outside the input: zero)
which does the convolution's FLOPs only (no zeros) from 0.25 MB of weights (default model), with B*S GEMM
rows instead of B. The gather-sum is elementwise work that inductor fuses with the GroupNorm, Mish and FiLM
after it; without that fusion it is many small kernels and the dense core is faster (ONNX Runtime and eager
timings: docs/decisions.md, "backend=auto"). Same algebra as the dense core otherwise:
tabulated FiLM, scheduler constants folded into the output 1x1 conv, the same noise order; checked against the
reference loop.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from aermani.accel.sampler.lowering import CoreBase, f32


def conv_taps(conv: nn.Conv1d | nn.ConvTranspose1d, s_in: int):
    """A Conv1d / ConvTranspose1d on s_in positions as (W (C_in, k*C_out), bias (C_out,), index (k, S_out)):
    y[s] = sum_j (x[index[j, s]] @ W_j) + bias, where index == s_in stands for a zero (padding) row."""
    w = conv.weight.detach().double()
    k, (stride,), (pad,) = w.shape[-1], conv.stride, conv.padding
    if isinstance(conv, nn.ConvTranspose1d):  # y[t] += x[i] W_j where t = i*stride + j - pad
        s_out = (s_in - 1) * stride - 2 * pad + k
        taps = [w[:, :, j] for j in range(k)]

        def source(t, j):
            i, r = divmod(t + pad - j, stride)
            return i if r == 0 and 0 <= i < s_in else s_in
    else:  # y[s] += x[s*stride + j*dilation - pad] W_j
        (dil,) = conv.dilation
        s_out = (s_in + 2 * pad - dil * (k - 1) - 1) // stride + 1
        taps = [w[:, :, j].T for j in range(k)]

        def source(s, j):
            i = s * stride + j * dil - pad
            return i if 0 <= i < s_in else s_in
    index = torch.tensor([[source(s, j) for s in range(s_out)] for j in range(k)], dtype=torch.long)
    bias = conv.bias.detach().double() if conv.bias is not None else torch.zeros(taps[0].shape[1], dtype=torch.float64)
    return f32(torch.cat(taps, 1)), f32(bias), index


def tap_sum(z: torch.Tensor, index: torch.Tensor, c_out: int) -> torch.Tensor:
    """z (B, S_in, k*C_out) -> (B, S_out, C_out): sum over taps j of z[:, index[j], j-th channel block]."""
    zp = F.pad(z, (0, 0, 0, 1))  # row S_in is the zero row
    y = zp[:, index[0], :c_out]
    for j in range(1, index.shape[0]):
        y = y + zp[:, index[j], j * c_out : (j + 1) * c_out]
    return y


def shifted_tap_sum(z: torch.Tensor, k: int, c_out: int, left: int | None = None, dilation: int = 1) -> torch.Tensor:
    """tap_sum for a stride-1 convolution whose tap j reads position s + j*dilation - left, with static slices
    (inductor vectorizes them better than an index gather). left = None: 'same' padding, k//2 * dilation."""
    left = k // 2 * dilation if left is None else left
    s = z.shape[1]
    zp = F.pad(z, (0, 0, left, (k - 1) * dilation - left))
    y = zp[:, 0:s, :c_out]
    for j in range(1, k):
        y = y + zp[:, j * dilation : j * dilation + s, j * c_out : (j + 1) * c_out]
    return y


def group_norm_pm(x: torch.Tensor, groups: int, weight, bias, eps: float) -> torch.Tensor:
    """GroupNorm of a position-major (B, S, C) tensor (statistics over positions and the group's channels)."""
    b, s, c = x.shape
    v = x.view(b, s, groups, c // groups)
    mean = v.mean(dim=(1, 3), keepdim=True)
    var = (v - mean).pow(2).mean(dim=(1, 3), keepdim=True)
    return ((v - mean) * torch.rsqrt(var + eps)).view(b, s, c) * weight + bias


class _TapBlock:
    """One FiLM residual block: conv1 taps (+ the 1x1 residual as extra columns), conv2 taps, norms, FiLM slot."""

    def __init__(self, b, s: int, film_offset: int):
        self.c_out, self.s, self.film_offset = b.c_out, s, film_offset
        self.w1, self.b1, self.index1 = conv_taps(b.block1.conv, s)
        self.k1 = self.index1.shape[0]
        self.projected = not isinstance(b.skip, nn.Identity)
        if self.projected:
            self.w1 = torch.cat([self.w1, f32(b.skip.weight[:, :, 0].T)], 1)
            self.b_res = f32(b.skip.bias)
        self.w2, self.b2, self.index2 = conv_taps(b.block2.conv, s)
        self.k2 = self.index2.shape[0]
        self.groups, self.eps = b.block1.norm.num_groups, float(b.block1.norm.eps)
        self.n1 = (f32(b.block1.norm.weight), f32(b.block1.norm.bias))
        self.n2 = (f32(b.block2.norm.weight), f32(b.block2.norm.bias))

    def __call__(self, h: torch.Tensor, film: torch.Tensor) -> torch.Tensor:
        bsz, co, o = h.shape[0], self.c_out, self.film_offset
        z = torch.mm(h.reshape(-1, h.shape[-1]), self.w1).view(bsz, self.s, -1)
        a = shifted_tap_sum(z[:, :, : self.k1 * co], self.k1, co) + self.b1
        res = z[:, :, self.k1 * co :] + self.b_res if self.projected else h
        scale, shift = film[:, o : o + co].unsqueeze(1), film[:, o + co : o + 2 * co].unsqueeze(1)
        a = F.mish(group_norm_pm(a, self.groups, *self.n1, self.eps)) * scale + shift
        z = torch.mm(a.reshape(-1, co), self.w2).view(bsz, self.s, -1)
        a = shifted_tap_sum(z, self.k2, co) + self.b2
        return F.mish(group_norm_pm(a, self.groups, *self.n2, self.eps)) + res


class _TapResample:
    """Downsample (strided conv) or upsample (transposed conv) as taps."""

    def __init__(self, conv, s_in: int):
        self.w, self.b, self.index = conv_taps(conv, s_in)
        self.c_out, self.s_out = self.b.shape[0], self.index.shape[1]

    def __call__(self, h: torch.Tensor) -> torch.Tensor:
        z = torch.mm(h.reshape(-1, h.shape[-1]), self.w).view(h.shape[0], h.shape[1], -1)
        return tap_sum(z, self.index, self.c_out) + self.b


class TapsCore(CoreBase):
    """Same interface and numbers as dense_core.DenseCore, position-major taps inside."""

    def __init__(self, model):
        super().__init__(model)
        u = model.denoiser
        self.enc_taps = [c.permute(1, 2, 0).reshape(c.shape[1], -1).contiguous() for c in self.enc_w]
        # the U-Net as a plan: ("block", b) | ("push",) | ("resample", r) | ("concat",)
        self.plan: list[tuple] = []
        s, offset, blocks = self.S, 0, []

        def add_block(b):
            nonlocal offset
            self.plan.append(("block", _TapBlock(b, s, offset)))
            offset += 2 * b.c_out
            blocks.append(b)

        for i, level in enumerate(u.down):
            for b in level:
                add_block(b)
            if i < len(u.downsample):
                self.plan.append(("push",))
                self.plan.append(("resample", _TapResample(u.downsample[i], s)))
                s = self.plan[-1][1].s_out
        for b in u.mid:
            add_block(b)
        for up, level in zip(u.upsample, u.up):
            self.plan.append(("resample", _TapResample(up, s)))
            s = self.plan[-1][1].s_out
            self.plan.append(("concat",))
            for b in level:
                add_block(b)
        self.w_final, self.b_final, self.index_final = conv_taps(u.final.conv, s)
        self.k_final = self.index_final.shape[0]
        self.final_norm = (f32(u.final.norm.weight), f32(u.final.norm.bias))
        self.final_groups = u.final.norm.num_groups
        w_out, b_out = u.out.weight.detach().double()[:, :, 0].T, u.out.bias.detach().double()
        n = self.n_steps
        # x_prev = A x + zterm + h W_out B_k (no clip) or c1 x + c0 clamp(p x + q eps) [+ ce eps] + zterm
        self.w_out = f32(w_out)
        self.b_out = f32(b_out)
        self.w_out_k = f32(torch.stack([w_out * self.Bc[i] for i in range(n)]))
        self.b_out_k = f32(torch.stack([b_out * self.Bc[i] for i in range(n)]))
        self.w_q_k = f32(torch.stack([w_out * self.q[i] for i in range(n)]))
        self.b_q_k = f32(torch.stack([b_out * self.q[i] for i in range(n)]))
        self.coef = torch.tensor([[self.A[i], self.p[i], self.c0[i], self.c1[i], self.ce[i]] for i in range(n)],
                                 dtype=torch.float32)
        with torch.no_grad():  # FiLM per channel: timestep part tabulated (+1 on the scale), condition part a matmul
            t_feat = u.time_features(torch.tensor(self.timesteps, dtype=torch.long)).double()
            tab = []
            for b in blocks:
                ft = t_feat @ b.film_t.weight.double().T + b.film_t.bias.double()
                ft[:, : b.c_out] += 1.0
                tab.append(ft)
        self.film_tab = f32(torch.cat(tab, 1))  # (n_steps, F)
        self.film_w = f32(torch.cat([b.film_c.weight.double() for b in blocks], 0).T)  # (cond_dim, F)

    def encode(self, frames: torch.Tensor) -> torch.Tensor:
        """As CoreBase.encode, each causal dilated conv as one GEMM over its taps (time-major)."""
        if not self.has_encoder:
            return super().encode(frames)
        bsz, t, _ = frames.shape
        h = frames
        k = self.enc_k
        for j, w in enumerate(self.enc_taps):
            d, co = self.enc_dil[j], self.enc_b[j].shape[0]
            z = torch.mm(h.reshape(bsz * t, -1), w).view(bsz, t, k * co)
            y = shifted_tap_sum(z, k, co, left=(k - 1) * d, dilation=d)  # causal: taps read t - (k-1-j)*d
            y = torch.group_norm((y + self.enc_b[j]).transpose(1, 2), self.enc_groups, self.enc_gw[j],
                                 self.enc_gb[j], self.gn_eps)
            h = torch.tanh(y).transpose(1, 2)
        return self.condition_features(frames[:, -1], h.mean(1) if self.enc_mean else h[:, -1])

    def film(self, frames: torch.Tensor) -> torch.Tensor:
        """Per-step FiLM scale (+1) and shift of every block, (n_steps, B, F)."""
        return self.film_tab.unsqueeze(1) + torch.mm(self.encode(frames), self.film_w).unsqueeze(0)

    def step_noise(self, noise: torch.Tensor) -> torch.Tensor:
        """The additive term of every step, (n_steps, B, S, h_dim): sigma_k z_k (zero where a step draws none),
        plus B_k b_out when unclipped (the output conv's bias folded in)."""
        z = torch.cat([noise[1:], torch.zeros_like(noise[:1])], 0)[self.noise_index] * self.sigma.view(-1, 1, 1, 1)
        return z + self.b_out_k.view(-1, 1, 1, self.h_dim) if self.clip == 0.0 else z

    def forward(self, frames: torch.Tensor, noise: torch.Tensor, final_step: int = 0) -> torch.Tensor:
        bsz, rows = frames.shape[0], frames.shape[0] * self.S
        film = self.film(frames).unbind(0)
        x = noise[0].reshape(rows, self.h_dim)
        zt = self.step_noise(noise).reshape(-1, rows, self.h_dim).unbind(0)
        # per-step constants as views of stacked tensors: loaded by the kernels, not baked into each step's code
        coef, w_out_k = self.coef.unbind(0), self.w_out_k.unbind(0)
        w_q_k, b_q_k = self.w_q_k.unbind(0), self.b_q_k.unbind(0)
        for i in range(self.n_steps - final_step):
            h, skips = x.view(bsz, self.S, self.h_dim), []
            for op in self.plan:
                if op[0] == "block":
                    h = op[1](h, film[i])
                elif op[0] == "push":
                    skips.append(h)
                elif op[0] == "resample":
                    h = op[1](h)
                else:
                    h = torch.cat([h, skips.pop()], -1)
            c = h.shape[-1]
            zf = torch.mm(h.reshape(-1, c), self.w_final).view(bsz, h.shape[1], -1)
            h = shifted_tap_sum(zf, self.k_final, c) + self.b_final
            h = F.mish(group_norm_pm(h, self.final_groups, *self.final_norm, self.gn_eps)).reshape(rows, c)
            a, p, c0, c1, ce = coef[i].unbind(0)
            if self.clip > 0.0:  # x0 = clamp(p x + q eps), eps = h W_out + b_out with q folded into W
                x0 = torch.clamp(torch.addmm(b_q_k[i] + p * x, h, w_q_k[i]), -self.clip, self.clip)
                xn = zt[i] + c1 * x + c0 * x0
                if self.need_eps:  # DDIM: the unclipped eps enters the update too
                    xn = xn + ce * torch.addmm(self.b_out, h, self.w_out)
                x = xn
            else:
                x = torch.addmm(zt[i] + a * x, h, w_out_k[i])
        return x.view(bsz, self.S, self.h_dim)
