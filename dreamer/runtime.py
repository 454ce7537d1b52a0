"""How this process computes: device, CPU threads, the memory allocator and the precision.

Precision: ``float32``, ``bfloat16`` (matrix products and activations in bf16 under
``torch.autocast``; float32 master weights, optimiser state, losses, KLs, two-hot log-probs,
returns and norm statistics), or ``auto`` — bf16 where the device multiplies natively in it
(a CPU with AMX-BF16 or AVX512-BF16, a CUDA GPU of compute capability ≥ 8.0), float32 elsewhere.

Allocator: glibc returns every freed block above 32 MB (and the top of the heap) to the kernel, so
each large activation of an update is a fresh mmap whose pages fault in on first touch; on the
2-core machines here that made elementwise work on a 16384 × 724 float32 tensor 3–5× slower.
:func:`keep_freed_memory` tells glibc to keep freed memory for reuse (the process's RSS then stays
at its peak instead of oscillating around it).

Compiling: :func:`compiled` is ``torch.compile`` (inductor) with eager as the fallback, for the
step of the posterior scan (:meth:`dreamer.rssm.RSSM.compile_posterior`).
"""
from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import os
import platform
import warnings

import torch

from cli import UserError

PRECISIONS = ("auto", "float32", "bfloat16")


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise UserError("device=cuda requested but no CUDA device is available; use device=cpu")
    return torch.device(name)


def native_bfloat16(device: torch.device) -> bool:
    """Whether ``device`` multiplies bf16 matrices in hardware (so bf16 is faster than float32)."""
    if device.type == "cuda":
        return torch.cuda.get_device_capability(device)[0] >= 8
    if device.type == "cpu":
        return _cpu_flags() & {"amx_bf16", "avx512_bf16"} != set()
    return False


def _cpu_flags() -> set[str]:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def resolve_precision(name: str, device: torch.device) -> torch.dtype:
    if name not in PRECISIONS:
        raise UserError(f"precision must be one of {', '.join(PRECISIONS)}, got {name!r}")
    if name == "auto":
        return torch.bfloat16 if native_bfloat16(device) else torch.float32
    return getattr(torch, name)


def autocast(device: torch.device, dtype: torch.dtype):
    """The context the agent computes in: autocast to ``dtype``, or nothing for float32."""
    if dtype == torch.float32:
        return contextlib.nullcontext()
    return torch.autocast(device.type, dtype=dtype)


def compiled(fn, name: str):
    """``torch.compile(fn)`` as one graph, or ``fn`` itself from the first call whose compiling fails
    (no working C++ compiler, or code that dynamo would split into pieces — each piece recompiled per
    layer, slower than eager), with one warning naming ``name``: compiling is a speed option, never a
    reason for a run to stop."""
    # For the whole process: no compiled backward donates its buffers, since a backward through the
    # graph may retain it (the world model's gradient diagnostics take one per loss term), and a
    # backward compiles lazily, when it first runs, so a setting scoped to the call would not reach it.
    torch._functorch.config.donated_buffer = False
    current = torch.compile(fn, fullgraph=True)

    def call(*args):
        nonlocal current
        try:
            return current(*args)
        except (torch._dynamo.exc.BackendCompilerFailed, torch._dynamo.exc.Unsupported) as e:
            lines = [line for line in str(e).splitlines() if line.strip() and not line.endswith("raised:")]
            warnings.warn(f"torch.compile of {name} failed ({lines[0] if lines else type(e).__name__}); "
                          "it runs eagerly", stacklevel=2)
            current = fn
            return fn(*args)

    return call


_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD, _M_MMAP_MAX = -1, -3, -4


def keep_freed_memory() -> bool:
    """Make glibc keep freed memory for reuse (module docstring); False where it does not apply."""
    if platform.system() != "Linux":
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        ok = libc.mallopt(_M_MMAP_MAX, 0) and libc.mallopt(_M_TRIM_THRESHOLD, 2**31 - 1)
    except (OSError, AttributeError):  # not glibc (musl, …)
        return False
    return bool(ok)


def configure(threads: int) -> dict:
    """Threads and allocator for a training or evaluation process; returns what was set, and the CPUs
    this process may run on (where the system says: a sweep pins its runs)."""
    torch.set_num_threads(threads)
    cpus = {"cpus": sorted(os.sched_getaffinity(0))} if hasattr(os, "sched_getaffinity") else {}
    return {"threads": threads, "keep_freed_memory": keep_freed_memory(), **cpus}
