"""The Ray backend of `toolkit.executor`: the same `map_unordered`, over Ray actors.

Each worker is a Ray actor (`TaskWorker`, one CPU) that lives as long as the
executor, so what a task function caches per process (the models of
`toolkit.trials.run._models`, the catalog) loads once per worker, as in the
process pool; MuJoCo is built per task by the task code itself. Tasks are
handed to the least busy actor, at most `max_in_flight` at a time (two per
actor: one running, one queued so that the actor never waits on the driver),
and come back in completion order.

Faults: an actor whose process dies is restarted by Ray and its unfinished
tasks are run again (`task_retries` times each); a task that still cannot
finish is an `ExecutorError` naming it. A task that raises comes back as the
same `TaskError` the process pool gives (it is returned, not raised, so Ray
does not wrap it). The actors belong to this driver: when it exits, or is
killed, Ray ends them.

Without an address the executor starts a local Ray with `workers` CPUs; with
one it joins that cluster, after checking that something listens there (Ray
itself would retry for minutes before failing). It owns only the Ray
connection it opened: one made before by the caller is left open.
"""

from __future__ import annotations

import logging
import os
import socket
from collections.abc import Callable, Iterable, Iterator
from types import TracebackType
from typing import Any, TypeVar

from toolkit.executor import WORKER_ENV, ExecutorError, TaskError, run_task, task_name
from toolkit.thread_pools import thread_pool_env

T = TypeVar("T")
R = TypeVar("R")

INSTALL_HINT = "pip install 'naming-toolkit[ray]'"
TASKS_PER_WORKER = 2
_PROBE_TIMEOUT_S = 5.0

log = logging.getLogger(__name__)


class TaskWorker:
    """A Ray actor's body: runs `fn(task)` in its own process; the env is set before any task imports."""

    def __init__(self, env: dict[str, str]) -> None:
        os.environ.update(env)

    def run(self, fn: Callable[[Any], Any], task: Any) -> tuple[bool, Any]:
        try:
            return True, run_task(fn, task)
        except TaskError as exc:
            return False, exc

    def pid(self) -> int:
        return os.getpid()


def import_ray() -> Any:
    """The `ray` module; ExecutorError saying how to install it when it is missing."""
    try:
        import ray
    except ImportError as exc:
        raise ExecutorError(
            f"the ray executor needs Ray, which is not installed ({exc}); install it with: {INSTALL_HINT}"
        ) from exc
    return ray


def check_reachable(address: str, timeout_s: float = _PROBE_TIMEOUT_S) -> None:
    """ExecutorError naming `address` unless a TCP connection to its host:port opens ("auto" passes)."""
    if address == "auto":
        return
    hostport = address.removeprefix("ray://")
    host, sep, port = hostport.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ExecutorError(f"bad Ray address {address!r}: expected the head's HOST:PORT (or auto)")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except OSError as exc:
        raise ExecutorError(
            f"cannot reach a Ray cluster at {address}: {exc.strerror or exc} "
            f"(is `ray start --head` running there, and is the port open?)"
        ) from exc


class RayExecutor:
    """`workers` Ray actors (None: one per CPU of the cluster) at `address` ("" = a local Ray)."""

    def __init__(
        self,
        workers: int | None = None,
        *,
        address: str = "",
        max_in_flight: int | None = None,
        task_retries: int = 3,
    ) -> None:
        if workers is not None and workers < 1:
            raise ExecutorError(f"a Ray executor needs at least 1 worker, got {workers}")
        if task_retries < 0:
            raise ExecutorError(f"task_retries must be non-negative, got {task_retries}")
        self.workers = workers
        self.address = address
        self.task_retries = task_retries
        self._max_in_flight = max_in_flight
        self._ray: Any = None
        self._owns_connection = False
        self._actors: list[Any] = []
        self._closed = False

    def __enter__(self) -> RayExecutor:
        self.start()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    @property
    def max_in_flight(self) -> int:
        return self._max_in_flight or TASKS_PER_WORKER * max(1, len(self._actors))

    def start(self) -> None:
        """Connect (or start a local Ray) and create the actors; a no-op when started."""
        if self._closed:
            raise ExecutorError("the executor is closed")
        if self._actors:
            return
        ray = import_ray()
        self._ray = ray
        if not ray.is_initialized():
            self._connect(ray)
        try:
            count = self._worker_count(ray)
            actor = ray.remote(num_cpus=1, max_restarts=-1, max_task_retries=self.task_retries)(TaskWorker)
            self._actors = [actor.remote({**thread_pool_env(), **WORKER_ENV}) for _ in range(count)]
        except BaseException:
            self.close()
            raise
        log.info("ray executor: %d workers (%s)", count, self.address or "local Ray")

    def _connect(self, ray: Any) -> None:
        env = {"env_vars": {**thread_pool_env(), **WORKER_ENV}}
        if self.address:
            check_reachable(self.address)
        try:
            if self.address:
                ray.init(address=self.address, runtime_env=env, logging_level=logging.WARNING)
            else:
                ray.init(
                    num_cpus=self.workers or os.cpu_count() or 1,
                    include_dashboard=False,
                    runtime_env=env,
                    logging_level=logging.WARNING,
                )
        except (ConnectionError, ValueError, RuntimeError) as exc:
            where = f"the Ray cluster at {self.address}" if self.address else "a local Ray"
            raise ExecutorError(f"cannot start {where}: {exc}") from exc
        self._owns_connection = True

    def _worker_count(self, ray: Any) -> int:
        cpus = int(ray.cluster_resources().get("CPU", 0))
        count = self.workers or cpus
        if count < 1 or count > cpus:
            where = self.address or "the local Ray"
            raise ExecutorError(f"{where} has {cpus} CPUs, too few for {count} workers of one CPU each")
        return count

    def close(self) -> None:
        """Kill the actors and close the Ray connection this executor opened; twice is harmless."""
        if self._closed:
            return
        self._closed = True
        ray, actors, self._actors = self._ray, self._actors, []
        if ray is None:
            return
        for actor in actors:
            ray.kill(actor, no_restart=True)
        if self._owns_connection:
            ray.shutdown()

    def worker_pids(self) -> list[int]:
        """The process id of each actor now (tests kill one to check the retries)."""
        self.start()
        return [int(pid) for pid in self._ray.get([a.pid.remote() for a in self._actors])]

    def map_unordered(self, fn: Callable[[T], R], tasks: Iterable[T]) -> Iterator[R]:
        self.start()
        ray = self._ray
        load = [0] * len(self._actors)
        pending: dict[Any, tuple[int, str]] = {}
        source = iter(tasks)
        exhausted = False
        try:
            while True:
                while not exhausted and len(pending) < self.max_in_flight:
                    task = next(source, _END)
                    if task is _END:
                        exhausted = True
                        break
                    k = load.index(min(load))
                    load[k] += 1
                    pending[self._actors[k].run.remote(fn, task)] = (k, task_name(task))
                if not pending:
                    return
                (ref,), _ = ray.wait(list(pending), num_returns=1)
                k, name = pending.pop(ref)
                load[k] -= 1
                yield self._result(ref, name)
        finally:
            # Abandoned early (an error, or the caller stopped): drop what is still queued, unless the
            # executor was closed first (its actors are gone, and so may be the connection).
            if not self._closed:
                for ref in pending:
                    ray.cancel(ref)

    def _result(self, ref: Any, name: str) -> Any:
        ray = self._ray
        try:
            ok, value = ray.get(ref)
        except ray.exceptions.RayError as exc:
            raise ExecutorError(
                f"a Ray worker died while running task {name} "
                f"(retried {self.task_retries} times): {type(exc).__name__}: {exc}"
            ) from exc
        if not ok:
            raise value
        return value


_END: Any = object()


__all__ = ["INSTALL_HINT", "RayExecutor", "TaskWorker", "check_reachable", "import_ray"]
