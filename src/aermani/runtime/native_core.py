"""backend="native": the tap-lowered reverse process (taps_core._TapsCore) run by one C++ loop.

Under torch.compile the tap core still pays ~1.5 ms of Python wrapper per call and inductor's GroupNorm
kernels put a group's 4-8 channels in the vector lanes, so batch 10 costs ~2.7x batch 1. native/reverse.cpp
writes the same algebra out (register-blocked small GEMMs, tap-sum, GroupNorm, Mish, FiLM, the scheduler
update) with no dispatch per op; the encoder, condition MLP and noise bookkeeping run once per call in torch.
Built on first use with the system C++ compiler (seconds; plain C ABI, no torch or Python headers) into a
cache keyed by the source and flags, loaded with ctypes.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import torch

SOURCE = Path(__file__).with_name("native") / "reverse.cpp"
# -ffast-math lets the compiler vectorize expf (Mish); results stay within 1e-5 of the reference (tests)
FLAGS = ["-O3", "-march=native", "-ffast-math", "-std=c++17", "-shared", "-fPIC"]
_LIB = None


def _cache_dir() -> Path:
    root = os.environ.get("AERMANI_NATIVE_CACHE") or Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return Path(root) / "aermani" / "native"


def _cpu_identity() -> str:
    """-march=native code runs only on the CPU it was built for: a cache shared across machines keys on it."""
    try:
        flags = [ln for ln in Path("/proc/cpuinfo").read_text().splitlines() if ln.startswith(("model name", "flags"))]
    except OSError:
        flags = []
    return platform.machine() + platform.processor() + "".join(sorted(set(flags)))


def library() -> ctypes.CDLL:
    """The compiled reverse-process library, built once per source/flags/compiler and cached."""
    global _LIB
    if _LIB is not None:
        return _LIB
    cxx = os.environ.get("CXX") or shutil.which("c++") or shutil.which("g++")
    if cxx is None or shutil.which(cxx) is None:
        raise RuntimeError(f"backend='native' needs a C++ compiler: c++ or g++ on PATH, or $CXX; got {cxx!r}")
    version = subprocess.run([cxx, "--version"], capture_output=True, text=True, check=False).stdout
    key = hashlib.sha256(SOURCE.read_bytes() + " ".join(FLAGS).encode() + version.encode()
                         + _cpu_identity().encode()).hexdigest()[:16]
    so = _cache_dir() / f"reverse-{key}.so"
    if not so.exists():
        so.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=so.parent) as tmp:  # build aside, then rename: no partial .so
            out = Path(tmp) / so.name
            r = subprocess.run([cxx, *FLAGS, str(SOURCE), "-o", str(out)], capture_output=True, text=True,
                               check=False)
            if r.returncode != 0:
                raise RuntimeError(f"building {SOURCE.name} with {cxx} failed:\n{r.stderr[-2000:]}")
            os.replace(out, so)
    lib = ctypes.CDLL(str(so))
    lib.aermani_plan_create.argtypes = [ctypes.POINTER(ctypes.c_int64), ctypes.POINTER(ctypes.c_void_p),
                                        ctypes.c_float, ctypes.c_float]
    lib.aermani_plan_create.restype = ctypes.c_void_p
    lib.aermani_plan_destroy.argtypes = [ctypes.c_void_p]
    lib.aermani_plan_run.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_int]
    _LIB = lib
    return lib


class NativeCore:
    """Callable like the torch cores: (frames (B, L+1, F), noise (n_noise, B, S, h_dim), final_step) -> H."""

    def __init__(self, model, batch: int, threads: int | None = None):
        from aermani.runtime.taps_core import _TapsCore

        self.core = core = _TapsCore(model).eval()
        self.batch = int(batch)
        eps = {core.gn_eps} | {op[1].eps for op in core.plan if op[0] == "block"}  # gn_eps: the final norm's
        if len(eps) != 1:
            raise ValueError(f"backend='native' needs one GroupNorm eps across the U-Net, got {sorted(eps)}")
        # samples are independent through the whole reverse process: the batch is split into one part per
        # thread, each its own plan; ctypes drops the GIL, so the parts run in parallel
        threads = max(1, min(self.batch, threads or torch.get_num_threads()))
        sizes = [self.batch // threads + (i < self.batch % threads) for i in range(threads)]
        self.bounds = [sum(sizes[:i]) for i in range(threads + 1)]
        ints, self._keep = [0, core.S, core.h_dim, core.n_steps, core.film_tab.shape[1],
                            int(core.need_eps), len(core.plan)], []

        def conv(c_in, c_out, s_in, index, w=None, b=None):
            ints.extend([c_in, c_out, s_in, index.shape[1], index.shape[0], *index.flatten().tolist()])
            if w is not None:
                self._keep.extend([w, b])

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
                    self._keep.append(b.b_res)
                self._keep.extend([*b.n1, *b.n2])
            elif kind == "resample":
                r = op[1]
                conv(r.w.shape[0], r.c_out, s, r.index, r.w, r.b)
                s = r.s_out
        ints.append(core.final_groups)
        conv(core.w_final.shape[0], core.w_final.shape[0], s, core.index_final, core.w_final, core.b_final)
        self._keep.extend([*core.final_norm, core.w_out_k, core.w_q_k, core.b_q_k, core.w_out, core.b_out, core.coef])
        self._keep = [t.detach().float().contiguous() for t in self._keep]
        ptrs = (ctypes.c_void_p * len(self._keep))(*[t.data_ptr() for t in self._keep])
        self._lib, eps = library(), eps.pop()
        self._plans = [self._lib.aermani_plan_create((ctypes.c_int64 * len(ints))(n, *ints[1:]), ptrs, core.clip, eps)
                       for n in sizes]  # the plan copies the ints; the weights stay in self._keep
        self._pool = ThreadPoolExecutor(len(sizes) - 1) if len(sizes) > 1 else None
        self.n_steps, self.n_noise, self.S, self.h_dim, self.L1 = core.n_steps, core.n_noise, core.S, core.h_dim, core.L1

    def __del__(self):
        if getattr(self, "_pool", None):
            self._pool.shutdown()
        for plan in getattr(self, "_plans", []):
            self._lib.aermani_plan_destroy(plan)
        self._plans = []

    def __call__(self, frames: torch.Tensor, noise: torch.Tensor, final_step: int = 0) -> torch.Tensor:
        threads = torch.get_num_threads()
        # the torch ops here are tiny; with more threads torch's idle OpenMP workers spin on the cores the
        # C++ parts run on (measured at batch 10, two parts: 4.5 ms with 2 torch threads, 2.9 ms with 1)
        torch.set_num_threads(1)
        try:
            return self._run(frames, noise, final_step)
        finally:
            torch.set_num_threads(threads)

    def _run(self, frames, noise, final_step):
        c = self.core
        film, z = c.film(frames), c.step_noise(noise)
        x = noise[0].to(torch.float32, memory_format=torch.contiguous_format, copy=True)  # the C++ loop writes it
        parts = []
        for plan, b0, b1 in zip(self._plans, self.bounds, self.bounds[1:]):
            args = (film[:, b0:b1].contiguous(), z[:, b0:b1].float().contiguous())  # kept alive until the run returns
            parts.append((plan, x[b0:b1], *args))
        steps = c.n_steps - final_step

        def run(part):
            plan, xp, fp, zp = part
            self._lib.aermani_plan_run(plan, xp.data_ptr(), zp.data_ptr(), fp.data_ptr(), steps)

        pending = [self._pool.submit(run, p) for p in parts[1:]] if self._pool else []
        run(parts[0])
        for f in pending:
            f.result()
        return x
