"""Shared test set-up.

`toolkit.sim` picks the headless GL backend (MUJOCO_GL) and must be imported
before any test module imports `mujoco`; conftest is loaded first.
"""

import os
from collections.abc import Iterator

import pytest

import toolkit.sim  # noqa: F401


@pytest.fixture(scope="session")
def ray_cluster() -> Iterator[object]:
    """A real one-node Ray cluster (2 CPUs, 127.0.0.1) for the session, always stopped at the end
    (`tests/ray_cluster.py`). Without Ray installed the tests that need it skip, except under CI."""
    if not os.environ.get("CI"):
        pytest.importorskip("ray", reason="the ray extra is not installed (pip install -e '.[ray]')")
    from tests.ray_cluster import ray_cluster as start

    with start(cpus=2) as cluster, pytest.MonkeyPatch.context() as patch:
        for key, value in cluster.env.items():  # this process joins it as a driver too
            patch.setenv(key, value)
        yield cluster
