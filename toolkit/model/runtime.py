"""Process-level CPU settings for inference: torch's thread count, glibc's heap."""

from __future__ import annotations

import ctypes
import ctypes.util
import sys
from collections.abc import Iterator
from contextlib import contextmanager

import torch

# mallopt(3) parameters (glibc's malloc.h).
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
# Above every single activation of a batch-1 predict (the largest, 96x121x161
# float32, is 7.5 MB) and within every glibc's limit for the mmap threshold.
_MMAP_THRESHOLD_BYTES = 32 << 20
_TRIM_THRESHOLD_BYTES = 256 << 20


@contextmanager
def torch_threads(num_threads: int) -> Iterator[None]:
    """Use ``num_threads`` intra-op threads inside (0 = unchanged), then restore the old count."""
    before = torch.get_num_threads()
    if num_threads > 0:
        torch.set_num_threads(num_threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def keep_freed_memory() -> bool:
    """Have glibc keep freed activation buffers in the heap instead of unmapping them.

    By default glibc serves blocks above its mmap threshold with fresh mappings
    and trims the heap top, so each predict call faulted its activations back
    in page by page (~3,600 minor faults, ~5 ms of system time per call on this
    project's machines, `bench/bench_imdetr_latency.py`). Raising both
    thresholds keeps the pages mapped for the next call; the heap then holds
    the peak of a call (tens of MB) for the life of the process. Process-wide
    and idempotent (glibc has no call that undoes it); False (nothing
    changed) where the C library is not glibc.
    """
    if not sys.platform.startswith("linux"):
        return False
    libc = ctypes.CDLL(ctypes.util.find_library("c"))
    mallopt = getattr(libc, "mallopt", None)
    if mallopt is None:
        return False
    mmap_ok = mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD_BYTES)
    return bool(mmap_ok and mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD_BYTES))


__all__ = ["keep_freed_memory", "torch_threads"]
