"""Process-level settings of `toolkit.model.runtime`, checked on this process's own glibc."""

from __future__ import annotations

import resource
import sys

import pytest
import torch

from toolkit.model.runtime import keep_freed_memory, torch_threads


def _faults_per_allocation(repeats: int = 8) -> float:
    """Minor page faults per 8 MB tensor allocated, written and freed (as an activation is)."""
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(repeats):
        torch.empty(2 << 20, dtype=torch.float32).fill_(1.0)
    return (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / repeats


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc only")
def test_kept_heap_stops_faulting_activations_back_in() -> None:
    assert keep_freed_memory()
    _faults_per_allocation()  # the heap grows to hold the block once
    # Without the setting each 8 MB block is a fresh mapping: ~2,000 faults of 4 KiB pages.
    assert _faults_per_allocation() < 50


def test_torch_threads_restores_the_count() -> None:
    before = torch.get_num_threads()
    with torch_threads(1):
        assert torch.get_num_threads() == 1
    assert torch.get_num_threads() == before
    with torch_threads(0):
        assert torch.get_num_threads() == before
