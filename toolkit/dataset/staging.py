"""Scene files from workers that do not share the output folder's file system (`--worker-output`).

A scene task writes its files under its `root`. When the workers run on other
machines, `StagingExecutor` wraps another executor: each task runs on its
worker into a scratch folder of its own, its files are uploaded to
`URL/<dataset>/<task>/` (any fsspec URL: `s3://bucket/prefix` with s3fs
installed, `file:///mnt/exchange` on a shared mount), and the driver, before
it hands the task's result on, downloads them into the real folder (each file
written to a temporary name and renamed, so a file is whole or absent) and
deletes the staged copies. The driver then writes the shard tables and the
manifest as always, so resume, deduplication and the index behave as they do
without staging: a shard counts only once its tables are written, after all
of its scenes' files are in place. What an interrupted driver leaves staged is
overwritten when the task runs again.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import shutil
import tempfile
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

from toolkit.errors import ConfigError, DatasetError
from toolkit.executor import Executor, task_name


@dataclass(frozen=True)
class StagedTask:
    """A scene task (a dataclass with a `root` field) to run into scratch and upload under `prefix`."""

    fn: Callable[[Any], Any]
    task: Any
    prefix: str  # URL of this task's staged files

    @property
    def name(self) -> str:
        return task_name(self.task)


@dataclass(frozen=True)
class StagedResult:
    """The task's result, the files it wrote (relative to its root and to `prefix`), and where."""

    result: Any
    files: tuple[str, ...]
    prefix: str
    root: str  # the driver's folder the files belong in


def run_staged(staged: StagedTask) -> StagedResult:
    """Worker side: run the task into a scratch folder, upload what it wrote, drop the scratch."""
    scratch = Path(tempfile.mkdtemp(prefix="nametk-stage-"))
    try:
        result = staged.fn(dataclasses.replace(staged.task, root=str(scratch)))
        files = tuple(sorted(p.relative_to(scratch).as_posix() for p in scratch.rglob("*") if p.is_file()))
        fs, base = _filesystem(staged.prefix)
        for rel in files:
            target = f"{base}/{rel}"
            fs.makedirs(target.rpartition("/")[0], exist_ok=True)
            fs.put_file(str(scratch / rel), target)
        return StagedResult(result=result, files=files, prefix=staged.prefix, root=staged.task.root)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def fetch_staged(staged: StagedResult) -> None:
    """Driver side: move a task's staged files into its root, each renamed into place when whole."""
    fs, base = _filesystem(staged.prefix)
    for rel in staged.files:
        local = Path(staged.root) / rel
        local.parent.mkdir(parents=True, exist_ok=True)
        partial = local.with_name(local.name + ".part")
        try:
            fs.get_file(f"{base}/{rel}", str(partial))
        except OSError as exc:
            raise DatasetError(f"cannot fetch the staged file {staged.prefix}/{rel}: {exc}") from exc
        os.replace(partial, local)
    if staged.files:
        fs.rm(base, recursive=True)


class StagingExecutor:
    """`inner` with each task's files staged through `url` (the executor `inner` is closed with it)."""

    def __init__(self, inner: Executor, url: str) -> None:
        _filesystem(url)  # a bad URL or a missing fsspec backend fails now, before any work
        self.inner = inner
        self.url = url.rstrip("/")

    def __enter__(self) -> StagingExecutor:
        self.inner.__enter__()
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def close(self) -> None:
        self.inner.close()

    def map_unordered(self, fn: Callable[[Any], Any], tasks: Iterable[Any]) -> Iterator[Any]:
        staged = (StagedTask(fn, task, self._prefix(task)) for task in tasks)
        for done in self.inner.map_unordered(run_staged, staged):
            fetch_staged(done)
            yield done.result

    def _prefix(self, task: Any) -> str:
        if not dataclasses.is_dataclass(task) or not hasattr(task, "root"):
            raise ConfigError(f"--worker-output stages scene tasks (with a root), not {task_name(task)}")
        dataset = hashlib.sha256(str(Path(task.root).resolve()).encode()).hexdigest()[:12]
        key = hashlib.sha256(task_name(task).encode()).hexdigest()[:16]
        return f"{self.url}/{dataset}/{key}"


def _filesystem(url: str) -> tuple[Any, str]:
    try:
        from fsspec.core import url_to_fs
    except ImportError as exc:
        raise ConfigError(
            f"--worker-output needs fsspec ({exc}); install it with: pip install 'naming-toolkit[ray]'"
        ) from exc
    try:
        fs, path = url_to_fs(url)
    except (ImportError, ValueError) as exc:
        raise ConfigError(f"--worker-output {url}: {exc}") from exc
    return fs, str(path).rstrip("/")


def staged_if(executor: Executor, worker_output: str) -> Executor:
    """`executor`, staging its tasks' files through `worker_output` when one is given."""
    return StagingExecutor(executor, worker_output) if worker_output else executor
