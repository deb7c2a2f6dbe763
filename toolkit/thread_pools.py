"""Thread-pool settings for programs on shared CPUs (the CLI, the benchmarks).

They are environment variables, read when numpy and torch load, so a
program applies them first thing, before those imports:

    os.environ.update(thread_pool_env())

- ``OMP_WAIT_POLICY=PASSIVE``: spinning OpenMP threads wait for each other
  on shared cores; a batch-1 predict took 459 ms with the default policy
  against 63 ms with PASSIVE.
- ``OPENBLAS_NUM_THREADS=1``: after numpy's matrix products (the RGB-D
  proposals' table fit) OpenBLAS's second thread kept spinning on the other
  core, so the I-MDETR predict that followed lost it: 52.7 instead of
  39.1 ms, 103.7 instead of 54.4 ms of CPU (`bench/bench_imdetr_latency.py`).
"""

from __future__ import annotations

import os

THREAD_POOL_ENV = {"OMP_WAIT_POLICY": "PASSIVE", "OPENBLAS_NUM_THREADS": "1"}


def thread_pool_env() -> dict[str, str]:
    """`THREAD_POOL_ENV`, with the values the environment already sets taking precedence."""
    return {key: os.environ.get(key, value) for key, value in THREAD_POOL_ENV.items()}


__all__ = ["THREAD_POOL_ENV", "thread_pool_env"]
