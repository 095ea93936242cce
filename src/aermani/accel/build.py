"""Build one C++ source with the system compiler into a per-user cache and load it with ctypes (plain C ABI, no
torch or Python headers). Used by accel/sampler/backends/native.py (the reverse process) and accel/layers/fused.py (the
fused training kernels). The cache key covers the source, the flags, the compiler's version and the CPU, so a
changed source or another machine builds afresh; a build goes to a temporary name first, so a .so is never partial.

The kernels are built for this CPU (-march=native). AERMANI_NATIVE_MARCH=<target> (e.g. x86-64-v2, any value
the compiler's -march takes) builds them for that target instead: a machine shared by CPUs of several kinds, and
the test suite's proof that its float32 tolerances hold for another instruction set (README, tests).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import re
import tempfile
from pathlib import Path

from aermani.errors import UserError

# no -ffast-math: a shared object linked with it sets flush-to-zero for the loading thread, changing torch's
# results too (test_native_library_leaves_denormals_alone); the kernels' exp is written out instead
FLAGS = ["-O3", "-fno-math-errno", "-std=c++17", "-shared", "-fPIC"]
MARCH_ENV = "AERMANI_NATIVE_MARCH"


def march() -> str:
    """The -march target: $AERMANI_NATIVE_MARCH, else native; a value that is no target name is refused."""
    value = os.environ.get(MARCH_ENV, "").strip() or "native"
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.+-]*", value):
        raise UserError(f"{MARCH_ENV}={value!r} is not a -march target: use native or one the compiler knows, "
                        f"e.g. x86-64-v2, x86-64-v3, skylake-avx512")
    return value


class BuildError(RuntimeError):
    """The compiler ran and refused the source or its flags (a missing compiler is a plain RuntimeError)."""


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


def compiler(what: str) -> str:
    """The C++ compiler to use ($CXX, else c++ or g++ on PATH); RuntimeError naming `what` needs it if none."""
    cxx = os.environ.get("CXX") or shutil.which("c++") or shutil.which("g++")
    if cxx is None or shutil.which(cxx) is None:
        raise RuntimeError(f"{what} needs a C++ compiler: c++ or g++ on PATH, or $CXX; got {cxx!r}")
    return cxx


def load(source: Path, what: str, extra_flags: tuple[str, ...] = ()) -> ctypes.CDLL:
    """`source` compiled (once per source/flags/compiler/CPU, then from the cache) and loaded."""
    cxx = compiler(what)
    flags = [*FLAGS, f"-march={march()}", *extra_flags]
    version = subprocess.run([cxx, "--version"], capture_output=True, text=True, check=False).stdout
    key = hashlib.sha256(source.read_bytes() + " ".join(flags).encode() + version.encode()
                         + _cpu_identity().encode()).hexdigest()[:16]
    so = _cache_dir() / f"{source.stem}-{key}.so"
    if not so.exists():
        so.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=so.parent) as tmp:
            out = Path(tmp) / so.name
            r = subprocess.run([cxx, *flags, str(source), "-o", str(out)], capture_output=True, text=True,
                               check=False)
            if r.returncode != 0:
                raise BuildError(f"building {source.name} with {cxx} failed:\n{r.stderr[-2000:]}")
            os.replace(out, so)
    return ctypes.CDLL(str(so))
