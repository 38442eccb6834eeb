"""Which CPU segctl computes for: the library settings that make x86-64 machines give the same numbers.

Where segctl's numbers depend on the CPU (measured on mbac-link-wheel.toml, seed 0, and the
lookahead-actor test; docs/reproducibility.md has the figures):

- numba compiles for the host CPU, but without fast-math LLVM neither reorders nor fuses float
  operations: kernels built for znver4, haswell and a generic x86-64 give the same bits. Not pinned.
- OpenBLAS picks its kernels per core type (SkylakeX, Haswell, Zen, ...); their GEMMs sum in other
  orders, so mbac's least-squares fits differ in the last bits, and a learner that feeds on the fit
  diverges from there. This is what made a test pass on AVX-512 and fail on AVX2. Pinned.
- numpy dispatches its ufuncs (exp, sin, tanh, ...) to SIMD routines per CPU level, which round
  differently. Pinned.
- torch dispatches ATen's kernels per CPU capability and MKL by its code branch. Pinned.

A profile is a set of environment variables, read when those libraries load, so `apply` runs
before numpy or torch is imported (segctl/__init__.py). `SEGCTL_CPU_PROFILE` chooses one:

- `x86-64-v3` (the default on a CPU with AVX2 and FMA): numpy up to AVX2, OpenBLAS's Haswell
  kernels, MKL's AVX2 branch, ATen's avx2 kernels: the same numbers on any such Intel or AMD CPU.
- `x86-64-v2`: what a CPU without AVX2 computes (numpy's SSE4.2 baseline, OpenBLAS's Nehalem
  kernels, MKL's SSE4.2 branch, ATen's default kernels): the second profile CI runs the
  learning-outcome tests under.
- `native`: nothing pinned, each library picks for the host (the default where v3 cannot run).

`current()` reports what is actually in effect (a library loaded before segctl keeps its own
choice), for run.json.
"""

from __future__ import annotations

import os
import platform
import sys
from typing import Any

PROFILE_VARIABLE = "SEGCTL_CPU_PROFILE"
PROFILES: dict[str, dict[str, str]] = {
    "x86-64-v3": {
        "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
        "OPENBLAS_CORETYPE": "Haswell",
        "MKL_CBWR": "AVX2",
        "ATEN_CPU_CAPABILITY": "avx2",
    },
    "x86-64-v2": {
        "NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4 AVX512_ICL AVX512_SPR",
        "OPENBLAS_CORETYPE": "Nehalem",
        "MKL_CBWR": "SSE4_2",
        "ATEN_CPU_CAPABILITY": "default",
    },
    "native": {},
}
_REQUIRED_FLAGS = {"x86-64-v3": {"avx2", "fma"}, "x86-64-v2": {"sse4_2"}}


def cpu_flags() -> set[str]:
    """The host CPU's feature flags as Linux names them (empty where /proc/cpuinfo is not there)."""
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as handle:
            for line in handle:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as handle:
            for line in handle:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def runs_here(name: str, flags: set[str]) -> bool:
    """Whether the profile's kernels can run on a CPU with `flags` (an x86-64 one)."""
    return platform.machine() in ("x86_64", "AMD64") and _REQUIRED_FLAGS.get(name, set()) <= flags


def default_profile() -> str:
    return "x86-64-v3" if runs_here("x86-64-v3", cpu_flags()) else "native"


def chosen_profile() -> str:
    """The profile asked for (SEGCTL_CPU_PROFILE, empty meaning unset), or the default."""
    return os.environ.get(PROFILE_VARIABLE) or default_profile()


def profile_problem(name: str) -> str | None:
    """Why the profile cannot be used here, or None."""
    if name not in PROFILES:
        return f"{PROFILE_VARIABLE}={name!r} is not a CPU profile; choose from {', '.join(PROFILES)}"
    if name != "native" and not runs_here(name, cpu_flags()):
        return f"{PROFILE_VARIABLE}={name!r} needs an x86-64 CPU with {', '.join(sorted(_REQUIRED_FLAGS[name]))}"
    return None


def apply() -> str:
    """Set the chosen profile's variables for this process and what it starts (before numpy and torch
    load), each unless the user set it already (theirs wins; `current` shows what is in effect); a
    profile that cannot be used changes nothing (`profile_problem` says why; the CLI refuses)."""
    name = chosen_profile()
    if profile_problem(name) is None:
        for variable, value in PROFILES[name].items():
            os.environ.setdefault(variable, value)
    return name


def current() -> dict[str, Any]:
    """What the numbers of this process depend on: the CPU, and each library's choice for it."""
    record: dict[str, Any] = {"profile": chosen_profile(), "cpu": cpu_model(), "machine": platform.machine()}
    if "numpy" in sys.modules:
        from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

        enabled = [name for name in __cpu_dispatch__ if __cpu_features__.get(name)]
        record["numpy_simd"] = enabled[-1] if enabled else "baseline"
        from threadpoolctl import threadpool_info

        record["blas"] = [f"{lib.get('internal_api')} {lib.get('version')} {lib.get('architecture', '')}".strip()
                          for lib in threadpool_info() if lib.get("user_api") == "blas"]
    if "numba" in sys.modules:
        import llvmlite.binding
        import numba

        record["numba_target"] = numba.config.CPU_NAME or llvmlite.binding.get_host_cpu_name()
    if "torch" in sys.modules:
        record["torch_cpu"] = sys.modules["torch"].backends.cpu.get_cpu_capability()
    return record
