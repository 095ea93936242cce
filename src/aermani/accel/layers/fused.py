"""train_path="fused": each conv + GroupNorm + activation layer of the diffusion models as one autograd Function,
its elementwise work in C++ (accel/native/train_ops.cpp), the same function as the reference layers.

Activations are channel-last (B, T, C) throughout, the layout the models' inputs already have, so no transposes.
A conv layer's product: where both widths are multiples of 32 (float32, stride 1), C++ register tiles that read each
tap's input rows in place (forward, weight and input gradients; no im2col buffer); elsewhere im2col (C++) and
torch.mm (MKL) on the (B*T, k*C_in) buffer, col2im backward. Then one C++ pass for the conv bias, GroupNorm
statistics + affine + Mish or tanh (+ FiLM, + the residual add), which also writes the activation's derivative;
backward, one C++ pass pair (the exact derivative: dL/dz and its group sums, then through the normalization).
Upsampling and downsampling convolutions (no norm) are im2col + GEMM. The C++ work splits the batch over
torch.get_num_threads() threads of torch's own OpenMP pool (built with -fopenmp; without OpenMP on one thread).

Without a C++ compiler, or off CPU, the fused path falls back to the reference layers with one warning (usable()):
the three paths compute the same function, so a fused default must not stop training where it cannot run.
"""

from __future__ import annotations

import ctypes
import logging
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from aermani.accel import build as native_build
from aermani.accel.layers.fast import upsampler_weight

SOURCE = Path(__file__).parents[1] / "native" / "train_ops.cpp"
ACTS = {"mish": 0, "tanh": 1}  # the kernel's activation codes
_SUFFIX = {torch.float32: "f32", torch.float64: "f64"}
_LIB: ctypes.CDLL | None = None
_MISSING: str | None = None  # why the kernels do not build here, once known
_WARNED: set[str] = set()  # the non-CPU devices already warned about
log = logging.getLogger(__name__)


def library() -> ctypes.CDLL:
    """The compiled kernels (aermani.accel.build: built once, cached); RuntimeError where they cannot be built."""
    global _LIB
    if _LIB is None:
        try:  # -fopenmp: the kernels' threads are torch's OpenMP pool (torch is loaded, so libgomp.so.1 is its copy)
            lib = native_build.load(SOURCE, "train_path='fused'", extra_flags=("-fopenmp",))
        except native_build.BuildError as e:  # a compiler without OpenMP (Apple's clang): the kernels on one thread
            log.warning("train_path=fused: building with -fopenmp failed, its kernels run on one thread: %s",
                        str(e).splitlines()[0])
            lib = native_build.load(SOURCE, "train_path='fused'")
        p, i = ctypes.c_void_p, ctypes.c_int64
        for sfx in _SUFFIX.values():
            getattr(lib, f"aermani_gn_act_forward_{sfx}").argtypes = [p] * 11 + [i] * 4 + [ctypes.c_double, i, i]
            getattr(lib, f"aermani_gn_act_backward_{sfx}").argtypes = [p] * 14 + [i] * 5
            getattr(lib, f"aermani_im2col_{sfx}").argtypes = [p, p] + [i] * 9
            getattr(lib, f"aermani_col2im_{sfx}").argtypes = [p, p] + [i] * 9
            getattr(lib, f"aermani_mish_{sfx}").argtypes = [p, p, p, i]
            getattr(lib, f"aermani_gelu_tanh_{sfx}").argtypes = [p, p, p, i]
        for name in ("conv_forward", "conv_dx", "conv_dw"):
            getattr(lib, f"aermani_{name}_f32").argtypes = [p] * 3 + [i] * 9
        _LIB = lib
    return _LIB


def usable(device: torch.device | str = "cpu") -> bool:
    """Whether the fused kernels can run on `device` (CPU, where they build); each first False logs one warning,
    and the caller runs the reference layers instead."""
    global _MISSING
    device = torch.device(device)
    if device.type != "cpu":
        if device.type not in _WARNED:
            _WARNED.add(device.type)
            log.warning("train_path=fused runs on CPU only: on %s the loss uses the reference layers", device.type)
        return False
    if _LIB is not None:
        return True
    if _MISSING is None:
        try:
            library()
            return True
        except RuntimeError as e:
            _MISSING = str(e).splitlines()[0]
            log.warning("train_path=fused falls back to the reference layers: %s", _MISSING)
    return False


def _kernel(name: str, t: torch.Tensor):
    if t.dtype not in _SUFFIX:
        raise TypeError(f"train_path=fused runs float32 or float64 tensors, got {t.dtype}")
    return getattr(library(), f"aermani_{name}_{_SUFFIX[t.dtype]}")


def _ptr(t: torch.Tensor | None):
    return None if t is None else t.data_ptr()


class _Geometry:
    """A 1-D convolution over channel-last sequences: taps k, zero padding (left, right), stride, dilation."""

    def __init__(self, k: int, pad_left: int, pad_right: int, stride: int = 1, dilation: int = 1):
        self.k, self.pad_left, self.pad_right, self.stride, self.dilation = k, pad_left, pad_right, stride, dilation

    def t_out(self, t: int) -> int:
        return (t + self.pad_left + self.pad_right - self.dilation * (self.k - 1) - 1) // self.stride + 1

    def identity(self) -> bool:  # a 1x1 convolution reads x itself
        return self.k == 1 and self.pad_left == self.pad_right == 0 and self.stride == 1

    def im2col(self, x: torch.Tensor) -> torch.Tensor:
        """x (B, T, C) contiguous -> (B * T', k * C), tap-major."""
        B, T, C = x.shape
        if self.identity():
            return x.reshape(B * T, C)
        t_out = self.t_out(T)
        cols = torch.empty(B * t_out, self.k * C, dtype=x.dtype)
        _kernel("im2col", x)(x.data_ptr(), cols.data_ptr(), B, T, C, self.k, self.pad_left, self.stride,
                             self.dilation, t_out, torch.get_num_threads())
        return cols

    def col2im(self, dcols: torch.Tensor, shape) -> torch.Tensor:
        B, T, C = shape
        if self.identity():
            return dcols.view(B, T, C)
        dx = torch.empty(B, T, C, dtype=dcols.dtype)
        _kernel("col2im", dcols)(dcols.data_ptr(), dx.data_ptr(), B, T, C, self.k, self.pad_left, self.stride,
                                 self.dilation, self.t_out(T), torch.get_num_threads())
        return dx


class _Im2Col(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, geom: _Geometry):
        ctx.geom, ctx.shape = geom, x.shape
        return geom.im2col(x.contiguous())

    @staticmethod
    def backward(ctx, grad):
        return ctx.geom.col2im(grad.contiguous(), ctx.shape), None


class _ConvGNAct(torch.autograd.Function):
    """act(GroupNorm(conv(x))) [* (1 + film[:, :C]) + film[:, C:]] [+ res]; x (B, T, C_in), w2 (C_out, k*C_in)
    tap-major, film (B, 2 C_out) or None, res (B, T', C_out) or None -> (B, T', C_out)."""

    @staticmethod
    def forward(ctx, x, w2, bias, gamma, beta, film, res, geom: _Geometry, groups: int, eps: float, act: int):
        B, T = x.shape[:2]
        t_out, c_out = geom.t_out(T), w2.shape[0]
        h, saved = _conv_forward(x.contiguous(), w2, geom)  # no bias: the C++ pass adds it (addmm would copy it)
        out, dact = torch.empty_like(h), torch.empty_like(h)
        act_value = None if film is None else torch.empty_like(h)  # FiLM's scale gradient needs it
        mean, rstd = torch.empty(B, groups, dtype=h.dtype), torch.empty(B, groups, dtype=h.dtype)
        film = None if film is None else film.contiguous()
        res = None if res is None else res.contiguous()
        ptrs = map(_ptr, (h, bias, gamma, beta, film, res, out, act_value, dact, mean, rstd))
        _kernel("gn_act_forward", h)(*ptrs, B, t_out, c_out, groups, eps, act, torch.get_num_threads())
        ctx.save_for_backward(saved, w2, h, act_value, dact, bias, gamma, film, mean, rstd)
        ctx.meta = (geom, x.shape, res is not None)
        return out.view(B, t_out, c_out)

    @staticmethod
    def backward(ctx, gout):
        saved, w2, h, act_value, dact, bias, gamma, film, mean, rstd = ctx.saved_tensors
        geom, shape, has_res = ctx.meta
        gout = gout.contiguous()
        B, t_out, c_out = gout.shape
        dh = torch.empty_like(h)
        dgamma, dbeta, dbias = (torch.empty(c_out, dtype=h.dtype) for _ in range(3))
        dfilm = None if film is None else torch.empty_like(film)
        ptrs = map(_ptr, (gout, h, act_value, dact, bias, gamma, film, mean, rstd, dh, dgamma, dbeta, dbias, dfilm))
        _kernel("gn_act_backward", h)(*ptrs, B, t_out, c_out, mean.shape[1], torch.get_num_threads())
        dx, dw2 = _conv_backward(dh, saved, w2, geom, shape, ctx.needs_input_grad[0])
        return dx, dw2, dbias, dgamma, dbeta, dfilm, gout if has_res else None, None, None, None, None


def _in_place(x: torch.Tensor, c_out: int, geom: _Geometry) -> bool:
    """Whether the C++ products that read the taps in place take this conv (float32, stride 1, both widths
    multiples of 32); others build the im2col buffer and use torch.mm."""
    return x.dtype == torch.float32 and geom.stride == 1 and x.shape[-1] % 32 == 0 and c_out % 32 == 0


def _tap_call(name: str, a, w, out, geom: _Geometry, x_shape, c_out: int):
    B, T, c_in = x_shape
    getattr(library(), f"aermani_{name}_f32")(a.data_ptr(), w.data_ptr(), out.data_ptr(), B, T, c_in, c_out, geom.k,
                                             geom.pad_left, geom.dilation, geom.t_out(T), torch.get_num_threads())
    return out


def _conv_forward(x: torch.Tensor, w2: torch.Tensor, geom: _Geometry):
    """(h (B*T', C_out) without bias, what the backward reads: x itself or its im2col buffer)."""
    B, T, c_in = x.shape
    c_out = w2.shape[0]
    if _in_place(x, c_out, geom):
        h = torch.empty(B * geom.t_out(T), c_out)
        return _tap_call("conv_forward", x, w2.t().contiguous(), h, geom, x.shape, c_out), x
    cols = geom.im2col(x)
    return cols.mm(w2.t()), cols


def _conv_backward(dh: torch.Tensor, saved: torch.Tensor, w2: torch.Tensor, geom: _Geometry, shape, need_dx: bool):
    """(dx or None, dw2) from dh (B*T', C_out) and _conv_forward's saved tensor."""
    c_out = w2.shape[0]
    if saved.dim() == 3:  # x: the in-place products
        dw2 = _tap_call("conv_dw", dh, saved, torch.empty_like(w2), geom, shape, c_out)
        dx = _tap_call("conv_dx", dh, w2.contiguous(), torch.empty(shape), geom, shape, c_out) if need_dx else None
        return dx, dw2
    return (geom.col2im(dh.mm(w2), shape) if need_dx else None), dh.t().mm(saved)


class _Elementwise(torch.autograd.Function):
    """An elementwise activation whose forward kernel also writes its derivative (the backward is one product)."""

    kernel = ""  # the C++ kernel's name

    @classmethod
    def forward(cls, ctx, x):
        x = x.contiguous()
        out, dact = torch.empty_like(x), torch.empty_like(x)
        _kernel(cls.kernel, x)(x.data_ptr(), out.data_ptr(), dact.data_ptr(), x.numel())
        ctx.save_for_backward(dact)
        return out

    @staticmethod
    def backward(ctx, grad):
        return grad * ctx.saved_tensors[0]


class _Mish(_Elementwise):
    kernel = "mish"


class _GeluTanh(_Elementwise):
    """GPT-2's tanh-approximate GELU, F.gelu(x, approximate="tanh")."""

    kernel = "gelu_tanh"


def _taps(conv: nn.Conv1d) -> torch.Tensor:
    """Conv1d weight (C_out, C_in, k) -> (C_out, k * C_in), tap-major like im2col's columns."""
    return conv.weight.permute(0, 2, 1).reshape(conv.out_channels, -1)


def conv_gn_act(x, conv: nn.Conv1d, norm: nn.GroupNorm, act: str, pad: tuple[int, int] | None = None, film=None,
                res=None) -> torch.Tensor:
    """act(norm(conv(x))) [FiLM] [+ res] of channel-last x (B, T, C_in); pad (left, right), default conv's own."""
    if conv.bias is None or norm.weight is None:
        raise ValueError(f"train_path=fused needs a conv with a bias and an affine GroupNorm, got {conv}, {norm}")
    (stride,), (dilation,), k = conv.stride, conv.dilation, conv.kernel_size[0]
    pad = pad if pad is not None else (conv.padding[0],) * 2
    geom = _Geometry(k, *pad, stride, dilation)
    return _ConvGNAct.apply(x, _taps(conv), conv.bias, norm.weight, norm.bias, film, res, geom, norm.num_groups,
                            norm.eps, ACTS[act])


def plain_conv(x, layer: nn.Conv1d) -> torch.Tensor:
    """layer(x) without a norm, its own (symmetric) padding, for channel-last x (B, T, C_in) -> (B, T', C_out)."""
    (stride,), (dilation,), (pad,), k = layer.stride, layer.dilation, layer.padding, layer.kernel_size[0]
    cols = _Im2Col.apply(x, _Geometry(k, pad, pad, stride, dilation))
    return F.linear(cols, _taps(layer), layer.bias).view(x.shape[0], -1, layer.out_channels)


def conv_transpose1d_x2(x, up: nn.ConvTranspose1d) -> torch.Tensor:
    """The U-Net's kernel-4 stride-2 upsampler of channel-last x (B, T, C) -> (B, 2T, C_out)."""
    w3, b3 = upsampler_weight(up)
    cols = _Im2Col.apply(x, _Geometry(3, 1, 1))
    return F.linear(cols, w3, b3).view(x.shape[0], 2 * x.shape[1], up.out_channels)


def pointwise(x, conv: nn.Conv1d) -> torch.Tensor:
    return F.linear(x, conv.weight[..., 0], conv.bias)


class FusedLayers:
    """train_path="fused": the diffusion models' layers in fused form over channel-last activations (the members of a
    layer set: models/layers.py)."""

    channel_axis, time_axis = -1, 1

    @staticmethod
    def enter(x):  # the U-Net's input (B, S, h_dim) and the encoder's frames are already channel-last
        return x

    @staticmethod
    def features(net, k, cond):
        """net.time_features(k), net.cond_features(cond): the time MLP once per distinct step (K of them, not B;
        the same rows), the condition MLP's Mish in C++."""
        steps, index = torch.unique(k, return_inverse=True)
        first, _, second = net.cond_mlp
        return net.time_features(steps)[index], _Mish.apply(second(_Mish.apply(first(cond))))

    @staticmethod
    def block(b, x, t_feat, c_feat):
        film = b.film_t(t_feat) + b.film_c(c_feat)
        h = conv_gn_act(x, b.block1.conv, b.block1.norm, "mish", film=film)
        skip = x if isinstance(b.skip, nn.Identity) else pointwise(x, b.skip)
        return conv_gn_act(h, b.block2.conv, b.block2.norm, "mish", res=skip)

    @staticmethod
    def down(conv_layer, h):
        return plain_conv(h, conv_layer)

    @staticmethod
    def up(conv_layer, h):
        return conv_transpose1d_x2(h, conv_layer)

    @staticmethod
    def exit(net, h):
        return pointwise(conv_gn_act(h, net.final.conv, net.final.norm, "mish"), net.out)

    @staticmethod
    def causal_conv_tanh(conv, norm, h, pad: int):
        return conv_gn_act(h, conv, norm, "tanh", pad=(pad, 0))

    @staticmethod
    def mlp_act(mlp, h):  # GPT2Residual builds its blocks with GPT-2's tanh GELU
        return _GeluTanh.apply(h)
