"""The executor: serial and process pools agree, failures name their task."""

from __future__ import annotations

import os
from dataclasses import dataclass

import pytest

from toolkit.errors import NametkError
from toolkit.executor import (
    ExecutorError,
    ProcessExecutor,
    SerialExecutor,
    TaskError,
    make_executor,
    task_name,
)


@dataclass(frozen=True)
class PowerTask:
    base: int
    exponent: int

    @property
    def name(self) -> str:
        return f"power {self.base}^{self.exponent}"


def power(task: PowerTask) -> tuple[int, int, int]:
    if task.exponent < 0:
        raise ValueError(f"negative exponent {task.exponent}")
    return task.base, task.exponent, task.base**task.exponent


def worker_env(_: int) -> tuple[str | None, str | None]:
    return os.environ.get("LP_NUM_THREADS"), os.environ.get("OMP_NUM_THREADS")


TASKS = [PowerTask(b, e) for b in range(1, 6) for e in range(3)]


def test_process_and_serial_give_the_same_results() -> None:
    with SerialExecutor() as serial:
        expected = sorted(serial.map_unordered(power, TASKS))
    with ProcessExecutor(2, max_in_flight=3) as pool:
        got = sorted(pool.map_unordered(power, iter(TASKS)))
    assert got == expected
    assert (5, 2, 25) in got


@pytest.mark.parametrize("make", [SerialExecutor, lambda: ProcessExecutor(2)], ids=["serial", "process"])
def test_a_failing_task_is_named(make: object) -> None:
    tasks = [PowerTask(2, 1), PowerTask(3, -1), PowerTask(4, 1)]
    with make() as executor, pytest.raises(TaskError) as info:  # type: ignore[operator]
        list(executor.map_unordered(power, tasks))
    assert isinstance(info.value, NametkError)
    assert info.value.task_name == "power 3^-1"
    assert "power 3^-1" in str(info.value) and "negative exponent -1" in str(info.value)
    assert "ValueError" in info.value.detail


def test_workers_run_single_threaded_mesa_and_openmp() -> None:
    with ProcessExecutor(1) as pool:
        assert list(pool.map_unordered(worker_env, [0])) == [("1", "1")]


def test_tasks_without_a_name_are_named_by_repr() -> None:
    assert task_name(PowerTask(1, 2)) == "power 1^2"
    assert task_name((1, "a")) == "(1, 'a')"
    assert task_name("x" * 500).endswith("...")


def test_bad_worker_counts_are_refused() -> None:
    with pytest.raises(ExecutorError, match="at least 1 worker"):
        ProcessExecutor(0)
    with pytest.raises(ExecutorError, match="at least 1"):
        make_executor(-2)
    assert isinstance(make_executor(1), SerialExecutor)


def test_a_closed_executor_refuses_work() -> None:
    pool = ProcessExecutor(1)
    pool.close()
    pool.close()  # twice is harmless
    with pytest.raises(ExecutorError, match="closed"):
        list(pool.map_unordered(power, TASKS))


def sleep_and_report(path: str) -> None:
    """A task that writes its process id, then outlives any test."""
    import time
    from pathlib import Path

    Path(path).write_text(str(os.getpid()))
    time.sleep(120)


_DRIVER = """
import sys
from toolkit.executor import ProcessExecutor
from tests.test_executor import sleep_and_report
with ProcessExecutor(1) as ex:
    list(ex.map_unordered(sleep_and_report, [sys.argv[1]]))
"""


def test_workers_exit_when_their_driver_is_killed(tmp_path: object) -> None:
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    pid_file = Path(str(tmp_path)) / "worker.pid"
    root = Path(__file__).resolve().parent.parent
    driver = subprocess.Popen([sys.executable, "-c", _DRIVER, str(pid_file)], cwd=root)
    try:
        deadline = time.monotonic() + 60
        while not pid_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        worker = int(pid_file.read_text())
    finally:
        driver.send_signal(signal.SIGKILL)  # the driver alone, not its process group
        driver.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        try:
            os.kill(worker, 0)
        except ProcessLookupError:
            return
        time.sleep(0.2)
    os.kill(worker, signal.SIGKILL)
    raise AssertionError("the worker outlived its killed driver")
