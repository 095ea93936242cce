"""The dense lowering of the fast sampler's core (``lowering="dense"``; the default of every torch backend).

Short horizons make every convolution a small dense matrix on the channel-major flattened sequence (B, C*S): a
Conv1d, a strided Conv1d or a ConvTranspose1d is one addmm, and linear maps in a row (downsample -> conv,
upsample -> concat -> conv, the 1x1 skip) are multiplied together once here. GroupNorm works directly on (B, C*S):
group g is a contiguous chunk, affine weights repeated per step. The output 1x1 conv is folded into the update:
H^{k-1} = addmm(A_k H^k + zterm_k, h, B_k W_out). Checked against the reference loop.
"""

from __future__ import annotations

import copy

import torch
import torch.nn.functional as F
from torch import nn

from aermani.accel.sampler.lowering import CoreBase, f32

MAX_DENSE = 4096  # largest C*S for the dense lowering (a 4096^2 fp32 matrix is 64 MB)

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


class DenseCore(CoreBase):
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
        self.W_h = [f32(b.mats[0]) for b in blocks]
        self.W_s = [f32(b.mats[1]) if len(b.mats) > 1 else torch.zeros(0) for b in blocks]
        self.b_in = [f32(b.bias) for b in blocks]
        self.W2 = [f32(m) for m, _ in conv2]
        self.b2 = [f32(v) for _, v in conv2]
        self.groups = [n1.num_groups for n1, _ in norms]
        rep = [b.s for b in blocks]
        self.g1w = [f32(n1.weight.repeat_interleave(r)) for (n1, _), r in zip(norms, rep)]
        self.g1b = [f32(n1.bias.repeat_interleave(r)) for (n1, _), r in zip(norms, rep)]
        self.g2w = [f32(n2.weight.repeat_interleave(r)) for (_, n2), r in zip(norms, rep)]
        self.g2b = [f32(n2.bias.repeat_interleave(r)) for (_, n2), r in zip(norms, rep)]
        self.Wf, self.bf = f32(final[0]), f32(final[1])
        self.final_groups = unet.final.norm.num_groups
        self.gfw = f32(unet.final.norm.weight.repeat_interleave(spec.horizon))
        self.gfb = f32(unet.final.norm.bias.repeat_interleave(spec.horizon))
        W_out, b_out = out
        self.W_out, self.b_out = f32(W_out), f32(b_out)
        self.W_out_k = [f32(W_out * self.Bc[i]) for i in range(self.n_steps)]  # B_k folded in
        self.register_buffer("b_out_k", f32(torch.stack([b_out * self.Bc[i] for i in range(self.n_steps)])))
        self.W_q_k = [f32(W_out * self.q[i]) for i in range(self.n_steps)]  # clip path: q_k folded in
        self.qb_k = [f32(b_out * self.q[i]) for i in range(self.n_steps)]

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
        self.register_buffer("film_table", f32(torch.cat(tab, dim=1)))  # (n_steps, F)
        self.film_wc = f32(torch.cat(wc, dim=0).T)  # (cond_dim, F)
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

