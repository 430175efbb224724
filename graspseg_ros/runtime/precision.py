"""Which floating-point format the nets run in on this CPU.

bfloat16 inference (autocast, or a bf16 copy of the weights) is several times faster than float32 on CPUs with
native bf16 arithmetic (AVX512-BF16 or AMX: recent Xeons, Zen 4 and later), and several times *slower* on CPUs
without it, where oneDNN emulates bf16 (docs/results.md). Most laptops have no native bf16, so the default setting,
``'auto'``, uses bf16 only where the CPU has it.
"""
from __future__ import annotations

import torch

PRECISIONS: tuple[str, ...] = ("auto", "bf16", "fp32")


def native_bf16() -> bool:
    """True when this CPU has native bf16 arithmetic (AVX512-BF16 or AMX tiles), as torch reports it."""
    cpu = getattr(torch, "cpu", None)
    for probe in ("_is_avx512_bf16_supported", "_is_amx_tile_supported"):
        check = getattr(cpu, probe, None)
        try:
            if check is not None and bool(check()):
                return True
        except RuntimeError:  # a torch build without the probe's CPU info
            continue
    return False


def use_bf16(precision: str | bool | None = "auto") -> bool:
    """Whether to run in bf16 for ``precision`` (`PRECISIONS`): ``'auto'`` (or None: where the CPU has native bf16),
    ``'bf16'``, ``'fp32'``; True / False are taken as 'bf16' / 'fp32'. ValueError for an unknown setting."""
    if isinstance(precision, bool):
        return precision
    if precision is None or precision == "auto":
        return native_bf16()
    if precision == "bf16":
        return True
    if precision == "fp32":
        return False
    raise ValueError(f"precision must be one of {PRECISIONS} (or a bool), got {precision!r}")


def precision_name(bf16: bool) -> str:
    """'bf16' or 'fp32', for logs and benchmark output."""
    return "bf16" if bf16 else "fp32"


def cpu_summary() -> str:
    """The CPU's model name (Linux /proc/cpuinfo; else the platform's) and whether it has native bf16, for
    benchmark records."""
    import platform

    name = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as info:
            for line in info:
                if line.lower().startswith("model name"):
                    name = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{name}, {'native' if native_bf16() else 'no native'} bf16, torch {torch.__version__}"
