"""Which matmul precision planning uses on this CPU.

int8 (fbgemm, on x86) multiplies u8 activations by s8 weights. With AVX-512 VNNI one instruction
accumulates those products in int32, exactly. Without it (AVX2) fbgemm adds pairs of products in
int16, which saturates at 8-bit activations: on a Xeon with AVX-512 but no VNNI, int8 ranked 64
plans at Spearman 0.856 against float32. With 7-bit activations (``reduce_range``: 127 x 127 x 2
< 32767) the pairs never saturate, so there int8 plans with 7-bit activations, always: the
saturating path is never taken on such a CPU. bfloat16 pays only with the CPU's bfloat16 dot
products. fbgemm serves only x86; elsewhere (ARM: qnnpack, not measured here) ``auto`` plans in
float32. ``auto`` is read from the CPU's flags, so the same machine always gets the same
precision and a seed repeats:

=============================  =========================================
CPU flags                      ``auto``
=============================  =========================================
avx512_vnni                    int8 (8-bit activations)
avx512_bf16, no VNNI           bfloat16
avx2, no VNNI, no BF16         int8 (7-bit activations)
none of these (ARM, old x86)   float32
=============================  =========================================
"""

from __future__ import annotations

import functools
import platform
from pathlib import Path

PRECISIONS = ("float32", "bfloat16", "int8")
CHOICES = ("auto", *PRECISIONS)
# the flags each low precision needs to be fast and faithful (any one of them); int8 without
# avx512_vnni runs with 7-bit activations (fbgemm has no kernels for the 256-bit AVX-VNNI of some
# desktop CPUs: there it runs its AVX2 path)
NEEDS = {"int8": ("avx512_vnni", "avx2"), "bfloat16": ("avx512_bf16",)}
EXACT_INT8 = "avx512_vnni"  # int32 accumulation: 8-bit activations keep their full range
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


def int8_reduce_range(flags: frozenset[str] | None = None) -> bool:
    """Whether int8 quantises activations to 7 bits on a CPU with ``flags`` (default: this one):
    wherever it lacks VNNI, so that fbgemm's int16 pair sums cannot saturate."""
    flags = cpu_info()[1] if flags is None else flags
    return EXACT_INT8 not in flags


def resolve(precision: str, flags: frozenset[str] | None = None) -> str:
    """``auto`` -> the fastest precision that keeps the ranking here (the table above); any other
    name unchanged."""
    if precision not in CHOICES:
        raise ValueError(f"precision must be one of {CHOICES}, got {precision!r}")
    if precision != "auto":
        return precision
    flags = cpu_info()[1] if flags is None else flags
    if EXACT_INT8 in flags:
        return "int8"
    return next(p for p in ("bfloat16", "int8", "float32") if supported(p, flags))


def describe_choice(precision: str, flags: frozenset[str] | None = None) -> str:
    """What ``precision`` plans in on a CPU with ``flags``, and why, in a few words."""
    chosen = resolve(precision, flags)
    if chosen == "int8":
        return "int8 with 7-bit activations (no VNNI: 8-bit would saturate)" if int8_reduce_range(flags) \
            else "int8 (VNNI)"
    if chosen == "float32" and precision == "auto":
        return "float32 (no fbgemm int8 or bfloat16 dot products on this CPU)"
    return chosen
