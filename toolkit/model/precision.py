"""bf16 autocast on CPUs that do it fast (AMX or AVX512-BF16), fp32 elsewhere."""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator
from pathlib import Path

import torch

log = logging.getLogger(__name__)

_BF16_FLAGS = ("amx_bf16", "avx512_bf16")


def cpu_has_fast_bf16(cpuinfo: Path = Path("/proc/cpuinfo")) -> bool:
    """True when the CPU flags include AMX-BF16 or AVX512-BF16 (Linux /proc/cpuinfo)."""
    try:
        text = cpuinfo.read_text()
    except OSError:
        return False
    for line in text.splitlines():
        if line.startswith("flags"):
            flags = set(line.split(":", 1)[1].split())
            return any(flag in flags for flag in _BF16_FLAGS)
    return False


def resolve_precision(precision: str) -> str:
    """``auto`` -> ``bf16`` where the CPU supports it, else ``fp32``; others pass through."""
    if precision == "auto":
        resolved = "bf16" if cpu_has_fast_bf16() else "fp32"
        log.info("precision auto -> %s", resolved)
        return resolved
    return precision


@contextlib.contextmanager
def autocast(precision: str) -> Iterator[None]:
    """CPU bf16 autocast when ``precision == 'bf16'``; a no-op for fp32."""
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision == "bf16"):
        yield
