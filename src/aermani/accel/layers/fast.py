"""Training-speed forms of the few layers the diffusion models are made of, exact in float32 tolerance.

Over the short sequences here (S = 8 horizon steps, L+1 = 11 frames) oneDNN's Conv1d is slow, above all its
backward, and F.mish is a scalar loop on CPU. These rewrites take the same parameters, so gradients land on the
modules' own weights and checkpoints do not change:

- A Conv1d is one matrix product: the k shifted (strided, dilated) copies of the input, side by side along
  the channel axis, times the weight laid out tap-major (im2col without unfold, whose backward is slow).
  Activations stay channel-major (B, C, T) between layers, so GroupNorm and the pointwise ops run on
  contiguous memory; the convolution reads them through a transposed view.
- The kernel-4 stride-2 ConvTranspose1d (the U-Net's upsampler) is one product too: output step 2m takes
  taps (3, 1) of inputs (m-1, m), step 2m+1 taps (2, 0) of inputs (m, m+1).
- Mish is x * n / (n + 2) with n = e (e + 2), e = exp(x): the same function as x * tanh(softplus(x)), built
  from vectorized exp and arithmetic, with its derivative written out for the backward pass.

The convolutions become plain GEMMs, but the copies, concatenations and the several-kernel Mish take the saving
back, so on a CPU this path is not faster than the reference layers (docs/profile_training.md, "Fast path").
accel/layers/fused.py (train_path="fused") fuses that remainder.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from aermani.models.layers import ReferenceLayers


class _Im2Col(torch.autograd.Function):
    """Channel-major x (B, C, T) -> (B, T', k*C): the k zero-padded, shifted (strided, dilated) copies of the
    sequence side by side, tap-major. The backward adds the k gradient slices into one zeroed buffer (the
    generic slice/cat backward zero-fills a full buffer per tap)."""

    @staticmethod
    def forward(ctx, x, k: int, pad_left: int, pad_right: int, stride: int, dilation: int):
        xt = F.pad(x.transpose(1, 2), (0, 0, pad_left, pad_right))
        t_out = (xt.shape[1] - dilation * (k - 1) - 1) // stride + 1
        last = (t_out - 1) * stride + 1
        ctx.geom = (x.shape, k, pad_left, stride, dilation, last)
        return torch.cat([xt[:, j * dilation : j * dilation + last : stride] for j in range(k)], dim=-1)

    @staticmethod
    def backward(ctx, grad):
        (B, C, T), k, pad_left, stride, dilation, last = ctx.geom
        gx = grad.new_zeros(B, (k - 1) * dilation + last + pad_left + T, C)
        for j in range(k):
            gx[:, j * dilation : j * dilation + last : stride] += grad[..., j * C : (j + 1) * C]
        return gx[:, pad_left : pad_left + T].transpose(1, 2), None, None, None, None, None


def conv1d(x: torch.Tensor, conv: nn.Conv1d, pad_left: int, pad_right: int) -> torch.Tensor:
    """conv(x) for channel-major x (B, C, T) with explicit (left, right) zero padding -> (B, C_out, T')."""
    (stride,), (dilation,), k = conv.stride, conv.dilation, conv.kernel_size[0]
    cols = _Im2Col.apply(x, k, pad_left, pad_right, stride, dilation)
    w = conv.weight.permute(0, 2, 1).reshape(conv.out_channels, -1)  # tap-major, matching cols
    return F.linear(cols, w, conv.bias).transpose(1, 2)


def upsampler_weight(up: nn.ConvTranspose1d) -> tuple[torch.Tensor, torch.Tensor]:
    """ConvTranspose1d(kernel 4, stride 2, padding 1) as a 3-tap conv with 2 C_out outputs [even | odd], its
    (weight (2 C_out, 3 C_in) tap-major, bias); reshaping its (B, T, 2 C_out) output gives (B, 2T, C_out)."""
    if up.kernel_size != (4,) or up.stride != (2,) or up.padding != (1,) or up.output_padding != (0,):
        raise ValueError(f"conv_transpose1d_x2 needs kernel 4, stride 2, padding 1, got {up}")
    w = up.weight  # (C_in, C_out, 4)
    zero = torch.zeros_like(w[..., 0])
    even = torch.stack([w[..., 3], w[..., 1], zero], dim=-1)  # taps on inputs (m-1, m, m+1)
    odd = torch.stack([zero, w[..., 2], w[..., 0]], dim=-1)
    w3 = torch.cat([even, odd], dim=1).permute(1, 2, 0).reshape(2 * up.out_channels, -1)
    return w3, torch.cat([up.bias, up.bias])


def conv_transpose1d_x2(x: torch.Tensor, up: nn.ConvTranspose1d) -> torch.Tensor:
    """ConvTranspose1d(kernel 4, stride 2, padding 1) of channel-major x (B, C, T) -> (B, C_out, 2T)."""
    w3, b3 = upsampler_weight(up)
    y = F.linear(_Im2Col.apply(x, 3, 1, 1, 1, 1), w3, b3)  # (B, T, 2 C_out): [even | odd]
    return y.reshape(x.shape[0], 2 * x.shape[-1], up.out_channels).transpose(1, 2)


def pointwise(x: torch.Tensor, conv: nn.Conv1d) -> torch.Tensor:
    """A 1x1 Conv1d of channel-major x (B, C, T) as one matrix product -> (B, C_out, T)."""
    return F.linear(x.transpose(1, 2), conv.weight[..., 0], conv.bias).transpose(1, 2)


class _Mish(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x):
        e = torch.exp(x.clamp(max=20.0))  # above 20, n / (n + 2) is 1 in float32
        n = e * (e + 2.0)
        d = n + 2.0
        ctx.save_for_backward(x, e, d)
        return x * n / d

    @staticmethod
    def backward(ctx, grad):
        x, e, d = ctx.saved_tensors
        # d/dx [x n / d] = n / d + x * dn/dx * 2 / d^2 with n / d = 1 - 2 / d and dn/dx = 2 e (e + 1)
        r = d.reciprocal()
        return grad * ((1.0 - 2.0 * r) + 4.0 * x * e * (e + 1.0) * r * r)


def mish(x: torch.Tensor) -> torch.Tensor:
    return _Mish.apply(x)


def _conv_gn_mish(layer, x: torch.Tensor) -> torch.Tensor:
    """A ConvGNMish (models/unet.py) of channel-major x: its conv as a GEMM, then GroupNorm and exp-form Mish."""
    pad = layer.conv.padding[0]
    h = conv1d(x, layer.conv, pad, pad)
    return mish(F.group_norm(h, layer.norm.num_groups, layer.norm.weight, layer.norm.bias, layer.norm.eps))


class FastLayers(ReferenceLayers):
    """train_path="fast": the reference layer set (models/layers.py) with its convolutions as GEMMs and exp-form Mish;
    channel-major inside."""

    @staticmethod
    def block(b, h, t_feat, c_feat):
        scale, shift = b.film(t_feat, c_feat)
        out = _conv_gn_mish(b.block1, h) * scale + shift
        skip = h if isinstance(b.skip, nn.Identity) else pointwise(h, b.skip)
        return _conv_gn_mish(b.block2, out) + skip

    @staticmethod
    def down(conv, h):
        return conv1d(h, conv, conv.padding[0], conv.padding[0])

    @staticmethod
    def up(conv, h):
        return conv_transpose1d_x2(h, conv)

    @staticmethod
    def exit(net, h):
        return F.linear(_conv_gn_mish(net.final, h).transpose(1, 2), net.out.weight[..., 0], net.out.bias)

    @staticmethod
    def causal_conv_tanh(conv, norm, h, pad: int):
        return torch.tanh(norm(conv1d(h, conv, pad, 0)))
