"""The Ray executor against a real one-node cluster: same answers as serial, named failures, one
process per worker across tasks, a killed worker's task run again, clear errors before any work."""

from __future__ import annotations

import os
import signal
import sys
import time
from collections.abc import Iterator

import pytest

from tests.ray_cluster import RayCluster, free_port
from tests.test_executor import TASKS, PowerTask, power, worker_env
from toolkit.executor import Backend, ExecutorError, SerialExecutor, TaskError, make_executor
from toolkit.ray_executor import RayExecutor, check_reachable


def pid_of(task: PowerTask) -> tuple[int, int]:
    return task.base, os.getpid()


def slow_power(task: PowerTask) -> tuple[int, int, int]:
    time.sleep(1.0)
    return power(task)


@pytest.fixture(scope="module")
def cluster_driver(ray_cluster: RayCluster) -> Iterator[RayCluster]:
    """This process joins the cluster as a driver; the tests' task functions travel by value (the
    cluster's workers cannot import the tests package)."""
    import ray.cloudpickle

    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    ray.cloudpickle.register_pickle_by_value(sys.modules["tests.test_executor"])
    yield ray_cluster
    ray.cloudpickle.unregister_pickle_by_value(sys.modules["tests.test_executor"])
    ray.cloudpickle.unregister_pickle_by_value(sys.modules[__name__])


def test_ray_and_serial_give_the_same_results_and_failures(cluster_driver: RayCluster) -> None:
    with SerialExecutor() as serial:
        expected = sorted(serial.map_unordered(power, TASKS))
    backend = Backend("ray", cluster_driver.address)
    with make_executor(2, backend) as executor:
        assert isinstance(executor, RayExecutor)
        assert sorted(executor.map_unordered(power, iter(TASKS))) == expected
        with pytest.raises(TaskError) as info:
            list(executor.map_unordered(power, [PowerTask(2, 1), PowerTask(3, -1)]))
        assert info.value.task_name == "power 3^-1" and "negative exponent -1" in str(info.value)
        assert "ValueError" in info.value.detail
        # Workers are long-lived processes (what they cache loads once) with single-threaded Mesa.
        pids = {pid for _, pid in executor.map_unordered(pid_of, TASKS)}
        assert len(pids) == 2 and pids == set(executor.worker_pids())
        assert set(executor.map_unordered(worker_env, [0, 1])) == {("1", "1")}


def test_a_killed_worker_s_task_is_run_again(cluster_driver: RayCluster) -> None:
    tasks = [PowerTask(b, 2) for b in range(1, 9)]
    with RayExecutor(2, address=cluster_driver.address) as executor:
        victim = executor.worker_pids()[0]
        results = executor.map_unordered(slow_power, tasks)
        got = [next(results)]  # one task done: the victim is now running or holding others
        os.kill(victim, signal.SIGKILL)
        got += list(results)
        assert victim not in executor.worker_pids()
    assert sorted(got) == sorted(power(t) for t in tasks)  # none lost, none twice


def test_an_address_where_nothing_listens_is_named() -> None:
    address = f"127.0.0.1:{free_port()}"
    with pytest.raises(ExecutorError, match=rf"cannot reach a Ray cluster at {address}"):
        check_reachable(address, timeout_s=2)
    with pytest.raises(ExecutorError, match="bad Ray address 'nowhere'"):
        check_reachable("nowhere")


def test_without_ray_installed_the_error_says_how_to_install_it(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # what `import ray` meets where it is not installed
    with pytest.raises(ExecutorError, match=r"pip install 'naming-toolkit\[ray\]'"):
        make_executor(2, Backend("ray")).__enter__()


def test_bad_backends_are_config_errors() -> None:
    from toolkit.errors import ConfigError

    with pytest.raises(ConfigError, match="executor must be one of process, ray"):
        Backend("dask")
    with pytest.raises(ConfigError, match="needs executor ray"):
        Backend("process", "10.0.0.1:6379")
    with pytest.raises(ExecutorError, match="at least 1 worker"):
        RayExecutor(0)
