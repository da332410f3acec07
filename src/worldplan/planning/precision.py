"""Which matmul precision planning uses on this CPU.

int8 (fbgemm) is fast and keeps the ranking of plans only where the CPU has VNNI (one
instruction multiplies int8 and accumulates in int32); without it fbgemm adds pairs of products in
int16, which saturates: on a Xeon with AVX-512 but no VNNI int8 ranked 64 plans with Spearman
0.856 against float32, and ran 3-4 times slower than where it was tuned. bfloat16 pays only with
the CPU's bfloat16 dot products. ``auto`` picks int8 with VNNI, else bfloat16 with AVX-512 BF16,
else float32, from the CPU's flags: the same machine always gets the same precision, so a seed
repeats.
"""

from __future__ import annotations

import functools
import platform
from pathlib import Path

PRECISIONS = ("float32", "bfloat16", "int8")
CHOICES = ("auto", *PRECISIONS)
# the flags each low precision needs to be fast and faithful (any one of them)
# (fbgemm has no kernels for the 256-bit AVX-VNNI of some desktop CPUs: there it saturates too)
NEEDS = {"int8": ("avx512_vnni",), "bfloat16": ("avx512_bf16",)}
SHOWN_FLAGS = ("avx2", "avx512f", "avx512_vnni", "avx_vnni", "avx512_bf16", "amx_int8", "amx_bf16")


@functools.cache
def cpu_info() -> tuple[str, frozenset[str]]:
    """(model name, flags) of this CPU, from /proc/cpuinfo (Linux); elsewhere (name, no flags)."""
    name, flags = platform.processor() or platform.machine(), frozenset()
    try:
        text = Path("/proc/cpuinfo").read_text(errors="replace")
    except OSError:
        return name, flags
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip() == "model name" and value.strip():
            name = value.strip()
        elif key.strip() == "flags":
            flags = frozenset(value.split())
            break
    return name, flags


def cpu_summary() -> str:
    """One line for speed tables: the CPU model and the flags that decide the precision."""
    name, flags = cpu_info()
    shown = [f for f in SHOWN_FLAGS if f in flags]
    return f"{name} [{' '.join(shown) if shown else 'no AVX2/AVX-512 flags'}]"


def supported(precision: str, flags: frozenset[str] | None = None) -> bool:
    """Whether ``precision`` is fast and ranks plans like float32 on a CPU with ``flags``
    (default: this one)."""
    flags = cpu_info()[1] if flags is None else flags
    return precision == "float32" or any(f in flags for f in NEEDS[precision])


def resolve(precision: str, flags: frozenset[str] | None = None) -> str:
    """``auto`` -> the fastest precision that keeps the ranking here; any other name unchanged."""
    if precision not in CHOICES:
        raise ValueError(f"precision must be one of {CHOICES}, got {precision!r}")
    if precision != "auto":
        return precision
    return next(p for p in ("int8", "bfloat16", "float32") if supported(p, flags))
