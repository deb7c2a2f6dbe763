"""Running many independent tasks: serially, or over a local pool of processes.

A task is any picklable, self-describing object (a scene spec, a trial spec, a
log path); `fn` is a module-level function of one task. Results come back in
completion order (`map_unordered`), so each result should say which task it
belongs to. A task that raises surfaces as `TaskError`, a `NametkError` whose
message names the task (its `name` attribute when it has one, else its repr)
and carries the original traceback as text.

`ProcessExecutor` uses the spawn start method (MuJoCo and GL contexts do not
survive fork), one MuJoCo per process, with `LP_NUM_THREADS=1` and
`OMP_NUM_THREADS=1` so that Mesa's llvmpipe and OpenMP do not oversubscribe
the cores. It keeps at most `max_in_flight` tasks submitted, so `tasks` may be
a lazy, unbounded iterable and memory stays bounded. `toolkit.ray_executor`
implements the same protocol over Ray actors (a local Ray, or a cluster);
`make_executor` picks one from a `Backend`, and imports Ray only when it is
chosen.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from types import TracebackType
from typing import Any, Protocol, TypeVar

from toolkit.errors import ConfigError, NametkError

T = TypeVar("T")
R = TypeVar("R")

WORKER_ENV = {"LP_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
BACKENDS = ("process", "ray")
_NAME_LIMIT = 200


@dataclass(frozen=True)
class Backend:
    """Which executor runs the tasks: `process` (a local pool) or `ray`, which joins the cluster at
    `ray_address` (host:port of its head, or "auto") or, without one, starts a local Ray.
    The `[run]` keys `executor` and `ray_address` of pipeline and datagen files."""

    executor: str = "process"
    ray_address: str = ""

    def __post_init__(self) -> None:
        if self.executor not in BACKENDS:
            raise ConfigError(f"executor must be one of {', '.join(BACKENDS)}, got {self.executor!r}")
        if self.ray_address and self.executor != "ray":
            raise ConfigError(f"a Ray address ({self.ray_address}) needs executor ray, not {self.executor}")


class TaskError(NametkError):
    """A task raised; `task_name` says which, `detail` holds the original traceback."""

    def __init__(self, task_name: str, cause: str, detail: str = "") -> None:
        super().__init__(f"task {task_name} failed: {cause}")
        self.task_name, self.cause, self.detail = task_name, cause, detail

    def __reduce__(self) -> tuple[Any, ...]:
        # Exceptions pickle through self.args by default, which would lose the fields.
        return (TaskError, (self.task_name, self.cause, self.detail))


class ExecutorError(NametkError):
    """The executor itself broke (a worker process died, bad worker count)."""


class Executor(Protocol):
    """Runs `fn` over tasks; a context manager that owns its workers."""

    def map_unordered(self, fn: Callable[[T], R], tasks: Iterable[T]) -> Iterator[R]: ...

    def __enter__(self) -> Executor: ...

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None: ...

    def close(self) -> None: ...


def task_name(task: object) -> str:
    """How errors and logs name a task: its `name` attribute, else a shortened repr."""
    name = getattr(task, "name", None)
    if isinstance(name, str) and name:
        return name
    text = repr(task)
    return text if len(text) <= _NAME_LIMIT else text[: _NAME_LIMIT - 3] + "..."


def run_task(fn: Callable[[T], R], task: T) -> R:
    """Call `fn(task)`, turning any exception into a picklable TaskError naming the task."""
    try:
        return fn(task)
    except TaskError:
        raise
    except Exception as exc:
        raise TaskError(task_name(task), f"{type(exc).__name__}: {exc}", traceback.format_exc()) from exc


class SerialExecutor:
    """Runs tasks one after another in this process (tests, debugging, one core)."""

    def __enter__(self) -> SerialExecutor:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def close(self) -> None:
        """Nothing to release; present for the protocol."""

    def map_unordered(self, fn: Callable[[T], R], tasks: Iterable[T]) -> Iterator[R]:
        for task in tasks:
            yield run_task(fn, task)


def _init_worker(env: dict[str, str]) -> None:
    os.environ.update(env)
    # A driver killed outright (SIGKILL, or SIGTERM to it alone) cannot shut its pool down: the
    # workers would run their tasks on, orphaned, writing into the output folder. They follow it.
    threading.Thread(target=_exit_with_parent, args=(os.getppid(),), daemon=True).start()


def _exit_with_parent(parent: int, poll_s: float = 0.5) -> None:
    while os.getppid() == parent:
        time.sleep(poll_s)
    os._exit(1)


class ProcessExecutor:
    """A local pool of `workers` spawned processes; `max_in_flight` bounds submitted tasks."""

    def __init__(self, workers: int | None = None, *, max_in_flight: int | None = None) -> None:
        count = workers if workers is not None else (os.cpu_count() or 1)
        if count < 1:
            raise ExecutorError(f"a process pool needs at least 1 worker, got {count}")
        self.workers = count
        self.max_in_flight = max_in_flight if max_in_flight is not None else 2 * count
        if self.max_in_flight < 1:
            raise ExecutorError(f"max_in_flight must be at least 1, got {self.max_in_flight}")
        self._pool: cf.ProcessPoolExecutor | None = None
        self._closed = False

    def __enter__(self) -> ProcessExecutor:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def _ensure_pool(self) -> cf.ProcessPoolExecutor:
        if self._closed:
            raise ExecutorError("the executor is closed")
        if self._pool is None:
            self._pool = cf.ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_init_worker,
                initargs=(dict(WORKER_ENV),),
            )
        return self._pool

    def map_unordered(self, fn: Callable[[T], R], tasks: Iterable[T]) -> Iterator[R]:
        pool = self._ensure_pool()
        pending: dict[cf.Future[R], str] = {}
        source = iter(tasks)
        exhausted = False
        try:
            while True:
                while not exhausted and len(pending) < self.max_in_flight:
                    task = next(source, _END)
                    if task is _END:
                        exhausted = True
                        break
                    pending[pool.submit(run_task, fn, task)] = task_name(task)
                if not pending:
                    return
                done, _ = cf.wait(pending, return_when=cf.FIRST_COMPLETED)
                for future in done:
                    name = pending.pop(future)
                    yield _result(future, name)
        finally:
            for future in pending:
                future.cancel()


_END: Any = object()


def _result(future: cf.Future[R], name: str) -> R:
    try:
        return future.result()
    except TaskError:
        raise
    except cf.process.BrokenProcessPool as exc:
        raise ExecutorError(f"a worker process died while running task {name}: {exc}") from exc


def make_executor(workers: int | None, backend: Backend | None = None) -> Executor:
    """The executor `backend` names (default: the process pool) with `workers` workers (None: one per
    core, or per CPU of the Ray cluster). The pool with one worker is a SerialExecutor (no spawn
    cost); Ray keeps its actors even then, so that one Ray worker is what a cluster node runs."""
    if workers is not None and workers < 1:
        raise ExecutorError(f"workers must be at least 1, got {workers}")
    backend = backend or Backend()
    if backend.executor == "ray":
        from toolkit.ray_executor import RayExecutor

        return RayExecutor(workers, address=backend.ray_address)
    return SerialExecutor() if workers == 1 else ProcessExecutor(workers)
