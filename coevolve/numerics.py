"""Results that do not depend on the CPU: every run-time kernel choice is pinned for a run.

Three libraries choose their arithmetic at run time from the CPU's instruction set, and each choice
moves the last bits of results (and then, through the chaos of an episode, every later number):

- glibc's libm (sin, cos, atan2, exp, pow, ... called by PyBullet and by Python's `math`) has FMA
  variants selected by CPU feature;
- OpenBLAS (numpy's matrix products: the network, the ES gradient) picks its kernels per core
  type (`DYNAMIC_ARCH`);
- numpy dispatches its own ufunc loops (tanh, exp, ...) on AVX2 / AVX-512.

A run, its worker processes and its Hydra launcher's processes therefore start under an
environment that fixes all three to code every x86-64 CPU able to import numpy runs: glibc's SSE2
libm (FMA masked), OpenBLAS's Nehalem kernels on one thread, numpy's baseline loops (x86-64-v2).
glibc reads its tunables only when a process starts, so `ensure_pinned()` re-executes the
process under the pinned environment when it did not start under it; children inherit it.
Same code, same wheels and same glibc then give the same bytes on any x86-64 machine; other
architectures get their own (equally valid, but different) numbers, recorded in provenance.
"""

from __future__ import annotations

import os
import platform
import sys
from collections.abc import Mapping
from typing import Any

X86 = platform.machine().lower() in ("x86_64", "amd64")
BLAS_CORE = "Nehalem"  # SSE4.2: what numpy's own x86-64-v2 baseline already requires
PINNED_VARS: dict[str, str] = {"OPENBLAS_NUM_THREADS": "1"} | (
    {"OPENBLAS_CORETYPE": BLAS_CORE, "NPY_ENABLE_CPU_FEATURES": "X86_V2"} if X86 else {})
UNSET_VARS = ("NPY_DISABLE_CPU_FEATURES",) if X86 else ()  # numpy refuses it beside ENABLE
# glibc >= 2.33 spells the features without the suffix, older ones with it; unknown names are
# ignored, so both spellings are given
HWCAPS_MASK = ("-AVX2_Usable", "-FMA_Usable", "-FMA4_Usable", "-AVX2", "-FMA", "-FMA4") if X86 \
    else ()
HWCAPS = "glibc.cpu.hwcaps"


def _tunables(value: str) -> str:
    """A GLIBC_TUNABLES value with the FMA masks added to its hwcaps item (others kept)."""
    items = [item for item in value.split(":") if item]
    for i, item in enumerate(items):
        name, _, masks = item.partition("=")
        if name == HWCAPS:
            have = [m for m in masks.split(",") if m]
            items[i] = f"{HWCAPS}=" + ",".join(have + [m for m in HWCAPS_MASK if m not in have])
            return ":".join(items)
    return ":".join([*items, f"{HWCAPS}=" + ",".join(HWCAPS_MASK)])


def pinned_environ(env: Mapping[str, str]) -> dict[str, str]:
    """`env` with every kernel choice pinned (the user's own settings of those keys replaced)."""
    out = {k: v for k, v in env.items() if k not in UNSET_VARS} | PINNED_VARS
    if HWCAPS_MASK:
        out["GLIBC_TUNABLES"] = _tunables(env.get("GLIBC_TUNABLES", ""))
    return out


def native_environ(env: Mapping[str, str]) -> dict[str, str]:
    """`env` without the pins: every library picks its kernels from this CPU (for benchmarks and
    tests that show what the pin changes)."""
    return {k: v for k, v in env.items() if k not in PINNED_VARS and k != "GLIBC_TUNABLES"}


def start_environ() -> dict[str, str]:
    """The environment this process started with (glibc and numpy read theirs only then)."""
    try:
        raw = open("/proc/self/environ", "rb").read()  # noqa: SIM115 (one read)
    except OSError:
        return dict(os.environ)
    pairs = (entry.partition(b"=") for entry in raw.split(b"\0") if entry)
    return {k.decode(errors="replace"): v.decode(errors="replace") for k, _, v in pairs}


def is_pinned(env: Mapping[str, str] | None = None) -> bool:
    """Whether `env` (default: this process's start environment) is already pinned."""
    env = start_environ() if env is None else env
    return pinned_environ(env) == dict(env)


def ensure_pinned() -> None:
    """Re-execute this process (same interpreter, same arguments) under the pinned environment,
    unless it started under it. Call it before computing anything that feeds a result."""
    if is_pinned():
        return
    sys.stdout.flush()
    sys.stderr.flush()
    os.execve(sys.executable, [sys.executable, *sys.orig_argv[1:]],
              pinned_environ(os.environ))


def state() -> dict[str, Any]:
    """What this process computes with, for provenance: a resume elsewhere compares it."""
    import numpy as np
    import threadpoolctl

    blas = [{k: info.get(k) for k in ("internal_api", "version", "architecture", "num_threads")}
            for info in threadpoolctl.threadpool_info() if info.get("user_api") == "blas"]
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    libc, libc_version = platform.libc_ver()
    return {
        "pinned": is_pinned(),
        "machine": platform.machine(),
        "libc": f"{libc} {libc_version}".strip(),
        "numpy": np.__version__,
        "numpy_dispatch": [f for f in __cpu_dispatch__ if __cpu_features__.get(f)],
        "blas": blas,
    }


def problems(current: Mapping[str, Any]) -> list[str]:
    """Why this process may not give CPU-independent results (empty when it will)."""
    out = []
    if not current.get("pinned"):
        out.append("the process did not start under the pinned environment "
                   "(coevolve.numerics.ensure_pinned)")
    if X86:
        cores = {b.get("architecture") for b in current.get("blas", [])}
        if cores and cores != {BLAS_CORE}:
            out.append(f"OpenBLAS runs {', '.join(map(str, sorted(cores)))} kernels, "
                       f"not {BLAS_CORE}")
        if current.get("numpy_dispatch"):
            out.append("numpy dispatches " + ", ".join(current["numpy_dispatch"]))
    return out


def differences(recorded: Mapping[str, Any], current: Mapping[str, Any]) -> list[str]:
    """What differs between the numerics a run was computed with and this process's."""
    keys = ("pinned", "machine", "libc", "numpy", "numpy_dispatch", "blas")
    return [f"{k}: {recorded.get(k)!r} -> {current.get(k)!r}" for k in keys
            if recorded.get(k) != current.get(k)]


if __name__ == "__main__":  # python -m coevolve.numerics [command ...]: run a command pinned
    if len(sys.argv) > 1:
        os.execvpe(sys.argv[1], sys.argv[1:], pinned_environ(os.environ))
    ensure_pinned()
    import json

    print(json.dumps(state() | {"problems": problems(state())}, indent=2))
