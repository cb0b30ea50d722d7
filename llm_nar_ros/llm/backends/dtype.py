"""Which float type the embedded model runs in: bfloat16 only where the CPU computes it natively."""

from __future__ import annotations


def cpu_has_bf16() -> bool:
    """Whether this CPU computes bfloat16 natively (AVX512-BF16 or AMX); without it bf16 is emulated and
    several times slower than fp32 (an AMD EPYC with AVX2 only: a 512-token prefill 15 s vs 2 s)."""
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("flags"):
                    flags = set(line.split(":", 1)[1].split())
                    return bool(flags & {"avx512_bf16", "amx_bf16"})
    except OSError:
        pass
    return False


def resolve_dtype(dtype: str) -> str:
    """``auto``: bfloat16 where the CPU has bf16 instructions, float32 elsewhere."""
    if dtype == "auto":
        return "bfloat16" if cpu_has_bf16() else "float32"
    return dtype
