"""The CPU a measured time depends on: its model name and its widest vector instructions.

The heuristic's latency and the training step differ by more than the targets' margins
between CPUs of the same core count: ONNX Runtime's convolutions and bfloat16 arithmetic
depend on the vector instructions (AVX2, AVX-512, AMX). So every benchmark table and the
model comparison name the CPU and its vector ISA beside the core count. Linux
``/proc/cpuinfo`` only; elsewhere the platform module's name and no ISA.
"""

from __future__ import annotations

import os
import platform
from pathlib import Path

CPUINFO = Path("/proc/cpuinfo")

# Widest first: the first group a CPU has names it. x86 ``flags``, then aarch64 ``Features``.
_ISA_LEVELS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("AVX-512 + AMX-BF16", ("avx512f", "amx_bf16")),
    ("AVX-512 BF16", ("avx512f", "avx512_bf16")),
    ("AVX-512", ("avx512f",)),
    ("AVX2 + VNNI", ("avx2", "avx_vnni")),
    ("AVX2", ("avx2",)),
    ("AVX", ("avx",)),
    ("SSE4.2", ("sse4_2",)),
    ("SVE", ("sve",)),
    ("NEON", ("asimd",)),
)


def _first_processor(cpuinfo: str | Path) -> dict[str, str] | None:
    """``key: value`` lines of the first processor block of ``cpuinfo``, or None where the
    file cannot be read."""
    try:
        text = Path(cpuinfo).read_text()
    except OSError:
        return None
    fields: dict[str, str] = {}
    for line in text.splitlines():
        if not line.strip():
            if fields:
                break
            continue
        key, sep, value = line.partition(":")
        if sep:
            fields.setdefault(key.strip(), value.strip())
    return fields


def cpu_flags(cpuinfo: str | Path = CPUINFO) -> set[str] | None:
    """The CPU's feature flags (x86 ``flags``, aarch64 ``Features``), or None where they
    cannot be read."""
    return _flags_of(_first_processor(cpuinfo))


def _flags_of(fields: dict[str, str] | None) -> set[str] | None:
    value = None if fields is None else fields.get("flags", fields.get("Features"))
    return None if value is None else set(value.split())


def vector_isa(flags: set[str] | None) -> str | None:
    """The widest vector instruction set among ``flags`` (e.g. "AVX2", "AVX-512 + AMX-BF16",
    "NEON"), or None when ``flags`` is None or names none of them."""
    if flags is None:
        return None
    return next((name for name, need in _ISA_LEVELS if flags.issuperset(need)), None)


def cpu_model(cpuinfo: str | Path = CPUINFO) -> str:
    """The CPU's model name (x86 ``model name``; aarch64 has none in cpuinfo), else what the
    platform module knows (the processor, or the machine type such as "aarch64")."""
    return _model_of(_first_processor(cpuinfo))


def _model_of(fields: dict[str, str] | None) -> str:
    name = (fields or {}).get("model name") or platform.processor() or platform.machine()
    return " ".join(name.split()) or "unknown CPU"


def describe_cpu(cpuinfo: str | Path = CPUINFO) -> str:
    """One phrase for a table header: "AMD EPYC, AVX2, 2 cpus" (``cpuinfo`` read once)."""
    fields = _first_processor(cpuinfo)
    isa = vector_isa(_flags_of(fields))
    parts = [_model_of(fields), *([isa] if isa else []), f"{os.cpu_count()} cpus"]
    return ", ".join(parts)
