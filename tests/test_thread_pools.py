"""The CLI's thread-pool settings reach numpy's OpenBLAS (a fresh interpreter each).

Only numpy's own BLAS is checked: OpenCV's wheel bundles a single-threaded one.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from toolkit.thread_pools import THREAD_POOL_ENV, thread_pool_env

pytest.importorskip("threadpoolctl")

_PROBE = (
    "import json, os, toolkit.cli, numpy\n"
    "from threadpoolctl import threadpool_info\n"
    "print(json.dumps({'omp': os.environ['OMP_WAIT_POLICY'], 'blas': "
    "[p['num_threads'] for p in threadpool_info() if 'numpy' in p['filepath']]}))"
)


def _probe(**env: str) -> dict[str, object]:
    clean = {k: v for k, v in os.environ.items() if k not in THREAD_POOL_ENV}
    out = subprocess.run(
        [sys.executable, "-c", _PROBE], env={**clean, **env}, capture_output=True, text=True, check=True
    )
    result: dict[str, object] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def test_the_cli_sets_the_pools_before_numpy_loads() -> None:
    assert _probe() == {"omp": "PASSIVE", "blas": [1]}


def test_values_already_set_win(monkeypatch: pytest.MonkeyPatch) -> None:
    assert _probe(OPENBLAS_NUM_THREADS="2", OMP_WAIT_POLICY="ACTIVE") == {"omp": "ACTIVE", "blas": [2]}
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "3")
    monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
    assert thread_pool_env() == {"OMP_WAIT_POLICY": "PASSIVE", "OPENBLAS_NUM_THREADS": "3"}
