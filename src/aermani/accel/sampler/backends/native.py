"""backend="native": the tap-lowered model (taps_core.TapsCore) run by one C++ call per batch part.

Under torch.compile the tap core still pays a Python wrapper per call, and inductor's GroupNorm kernels put a
group's 4-8 channels in the vector lanes, which scales poorly with the batch (docs/decisions.md,
"backend=auto"). native/reverse.cpp writes the whole call out: encoder, condition MLP and FiLM, then the K
steps (each convolution an implicit GEMM over its taps with register tiles, GroupNorm / Mish / FiLM fused per
row, the scheduler update with the step noise read in place), with no dispatch per op and no torch in the loop.
Built on first use with the system C++ compiler (seconds; plain C ABI, no torch or Python headers) into a cache
keyed by the source, flags, compiler and CPU, loaded with ctypes (aermani.accel.build, shared with the fused
training kernels).

The plan handed to C++ is an integer stream (sizes, tap tables, the U-Net's ops) plus the weights' pointers. Its
layout is written here (plan_ints) and read in reverse.cpp (aermani_plan_create); the stream opens with
PLAN_VERSION and its own length, and both sides refuse a stream whose version or length is not theirs.
"""

from __future__ import annotations

import ctypes
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import torch

from aermani.accel import build as native_build
from aermani.accel.sampler.backends.base import Backend
from aermani.accel.sampler.taps_core import TapsCore

PLAN_VERSION = 2  # bump with every change of the stream's layout, here and in reverse.cpp
SOURCE = Path(__file__).parents[2] / "native" / "reverse.cpp"
_LIB = None


def library() -> ctypes.CDLL:
    """The compiled reverse-process library, built once per source/flags/compiler and cached (aermani.accel.build)."""
    global _LIB
    if _LIB is not None:
        return _LIB
    lib = native_build.load(SOURCE, "backend='native'")
    lib.aermani_plan_version.restype = ctypes.c_int64
    if lib.aermani_plan_version() != PLAN_VERSION:
        raise RuntimeError(f"{lib._name} reads plan version {lib.aermani_plan_version()}, this package writes "
                           f"{PLAN_VERSION}")
    lib.aermani_plan_create.argtypes = [ctypes.POINTER(ctypes.c_int64), ctypes.c_int64,
                                        ctypes.POINTER(ctypes.c_void_p), ctypes.c_int64, ctypes.c_float,
                                        ctypes.c_float, ctypes.c_char_p, ctypes.c_int64]
    lib.aermani_plan_create.restype = ctypes.c_void_p
    lib.aermani_plan_destroy.argtypes = [ctypes.c_void_p]
    lib.aermani_plan_run.argtypes = [ctypes.c_void_p] * 3 + [ctypes.c_int64, ctypes.c_void_p, ctypes.c_int]
    _LIB = lib
    return lib


def _causal_index(t: int, k: int, dilation: int) -> torch.Tensor:
    """(k, t) input position of tap j at output t of a causal dilated conv: t - (k-1-j)*dilation; t = zero row."""
    return torch.tensor([[s - (k - 1 - j) * dilation if s >= (k - 1 - j) * dilation else t for s in range(t)]
                         for j in range(k)], dtype=torch.long)


def plan_ints(core, batch: int) -> tuple[list[int], list[torch.Tensor]]:
    """The ints and weight tensors aermani_plan_create reads, in its order (see reverse.cpp): [PLAN_VERSION,
    length, batch, ...]."""
    ints = [PLAN_VERSION, 0, batch, core.S, core.h_dim, core.n_steps, core.film_tab.shape[1], int(core.need_eps),
            core.L1, core.frame_dim]
    keep: list[torch.Tensor] = []

    def conv(c_in, c_out, s_in, index, w, b):
        ints.extend([c_in, c_out, s_in, index.shape[1], index.shape[0], *index.flatten().tolist()])
        keep.extend([w, b])

    def linear(w_t, b):  # w_t: (in, out)
        ints.extend(w_t.shape)
        keep.extend([w_t, b])

    layers = len(core.enc_taps) if core.has_encoder else 0
    ints.extend([layers, core.enc_groups, int(core.enc_mean)])
    for j in range(layers):
        d, k, w = core.enc_dil[j], core.enc_k, core.enc_taps[j]
        conv(w.shape[0], core.enc_b[j].shape[0], core.L1, _causal_index(core.L1, k, d),
             w, core.enc_b[j])
        keep.extend([core.enc_gw[j], core.enc_gb[j]])
    if layers:
        linear(core.enc_pw.t(), core.enc_pb)
    linear(core.cm[0].t(), core.cm[1])
    linear(core.cm[2].t(), core.cm[3])
    linear(core.film_w, torch.zeros(core.film_w.shape[1]))
    keep.append(core.film_tab)
    no_draw = core.n_noise - 1  # the taps core's index of its trailing zero row
    ints.extend(-1 if i == no_draw else i for i in core.noise_index.tolist())
    keep.extend([core.sigma, core.b_out_k])
    ints.append(len(core.plan))
    s = core.S
    for op in core.plan:
        kind = op[0]
        ints.append(("block", "push", "resample", "concat").index(kind))
        if kind == "block":
            b = op[1]
            ints.extend([int(b.projected), b.groups, b.film_offset])
            conv(b.w1.shape[0], b.c_out, s, b.index1, b.w1, b.b1)
            conv(b.c_out, b.c_out, s, b.index2, b.w2, b.b2)
            if b.projected:
                keep.append(b.b_res)
            keep.extend([*b.n1, *b.n2])
        elif kind == "resample":
            r = op[1]
            conv(r.w.shape[0], r.c_out, s, r.index, r.w, r.b)
            s = r.s_out
    ints.append(core.final_groups)
    conv(core.w_final.shape[0], core.w_final.shape[0], s, core.index_final, core.w_final, core.b_final)
    keep.extend([*core.final_norm, core.w_out_k, core.w_q_k, core.b_q_k, core.w_out, core.b_out, core.coef])
    ints[1] = len(ints)
    return ints, [t.detach().float().contiguous() for t in keep]


def check_plan(ints: list[int]) -> None:
    """The Python side of the stream's guard (reverse.cpp checks the same before reading on)."""
    if len(ints) < 2 or ints[0] != PLAN_VERSION or ints[1] != len(ints):
        head = ints[:2]
        raise ValueError(f"native plan must start [version {PLAN_VERSION}, its length {len(ints)}], got {head}")


def create_plan(lib, ints: list[int], ptrs, clip: float, eps: float) -> int:
    """One C++ plan; the library copies the ints (the weights behind ptrs must outlive the plan)."""
    check_plan(ints)
    err = ctypes.create_string_buffer(512)
    plan = lib.aermani_plan_create((ctypes.c_int64 * len(ints))(*ints), len(ints), ptrs, len(ptrs), clip, eps,
                                   err, len(err))
    if not plan:
        raise ValueError(f"native plan refused: {err.value.decode()}")
    return plan


class NativeCore:
    """Callable like the torch cores: (frames (B, L+1, F), noise (n_noise, B, S, h_dim), final_step) -> H.
    The whole call (encoder, condition MLP, FiLM, K steps) is one C++ run per part of the batch."""

    def __init__(self, model, batch: int, threads: int | None = None):
        """model: a diffusion model or its TapsCore."""
        self.core = core = model if isinstance(model, TapsCore) else TapsCore(model).eval()
        self.batch = int(batch)
        eps = {core.gn_eps} | {op[1].eps for op in core.plan if op[0] == "block"}  # gn_eps: the final norm's
        if len(eps) != 1:
            raise ValueError(f"backend='native' needs one GroupNorm eps across the U-Net, got {sorted(eps)}")
        # samples are independent through the whole reverse process: the batch is split into one part per
        # thread, each its own plan; ctypes drops the GIL, so the parts run in parallel
        threads = max(1, min(self.batch, threads or torch.get_num_threads()))
        sizes = [self.batch // threads + (i < self.batch % threads) for i in range(threads)]
        self.bounds = [sum(sizes[:i]) for i in range(threads + 1)]
        ints, self._keep = plan_ints(core, self.batch)
        ptrs = (ctypes.c_void_p * len(self._keep))(*[t.data_ptr() for t in self._keep])
        self._lib, eps, self._plans = library(), eps.pop(), []
        for n in sizes:
            ints[2] = n  # the part's batch
            self._plans.append(create_plan(self._lib, ints, ptrs, core.clip, eps))
        self._pool = ThreadPoolExecutor(len(sizes) - 1) if len(sizes) > 1 else None
        self.n_steps, self.n_noise, self.L1 = core.n_steps, core.n_noise, core.L1
        self.S, self.h_dim = core.S, core.h_dim

    def __del__(self):
        if getattr(self, "_pool", None):
            self._pool.shutdown()
        for plan in getattr(self, "_plans", []):
            self._lib.aermani_plan_destroy(plan)
        self._plans = []

    def __call__(self, frames: torch.Tensor, noise: torch.Tensor, final_step: int = 0) -> torch.Tensor:
        # the C++ loop reads both by pointer: shapes checked here, float32 and contiguous (a copy only if not)
        want_f, want_n = (self.batch, self.L1, self.core.frame_dim), (self.n_noise, self.batch, self.S, self.h_dim)
        if tuple(frames.shape) != want_f:
            raise ValueError(f"frames must have shape {want_f} (B, L+1, F), got {tuple(frames.shape)}")
        if tuple(noise.shape) != want_n:
            raise ValueError(f"noise must have shape {want_n} (n_noise, B, S, h_dim), got {tuple(noise.shape)}")
        if not 0 <= final_step < self.n_steps:
            raise ValueError(f"final_step must be in [0, {self.n_steps}), got {final_step}")
        frames, noise = frames.float().contiguous(), noise.float().contiguous()
        out = torch.empty(self.batch, self.S, self.h_dim)
        row = self.S * self.h_dim  # floats per sample in one noise draw
        frame_row = self.L1 * frames.shape[-1]
        steps = self.n_steps - final_step
        f0, n0, o0 = frames.data_ptr(), noise.data_ptr(), out.data_ptr()

        def run(i):
            b = self.bounds[i]
            self._lib.aermani_plan_run(self._plans[i], f0 + 4 * b * frame_row, n0 + 4 * b * row,
                                       self.batch * row, o0 + 4 * b * row, steps)

        pending = [self._pool.submit(run, i) for i in range(1, len(self._plans))] if self._pool else []
        run(0)
        for f in pending:
            f.result()
        return out


class NativeBackend(Backend):
    lowerings = ("taps",)

    @classmethod
    def unavailable(cls) -> str | None:
        try:
            library()
        except RuntimeError as e:
            return str(e).splitlines()[0]
        return None

    @classmethod
    def build(cls, core, batch: int, final_step: int, threads: int | None):
        return NativeCore(core, batch, threads=threads)
