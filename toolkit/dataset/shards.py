"""Running scene tasks into shards: streaming, resumable, deterministic.

Tasks are submitted in order and may finish in any order; the results of a
shard are buffered until all of its scenes are back, then its parquet files
are written (scenes first, instructions last: the completion marker) and
the manifest is saved. Nothing is kept once a shard is written, so memory
is bounded by the executor's in-flight tasks, not by the dataset's size.
A shard absent from the manifest is redone from scratch on resume; rows
are sorted by scene order, so the result depends neither on the worker
count nor on interruptions.
"""

from __future__ import annotations

import logging
import shutil
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from toolkit.dataset.layout import INSTRUCTIONS_TABLE, SCENES_TABLE, shard_dir, shard_name
from toolkit.dataset.manifest import Manifest, ShardEntry
from toolkit.dataset.tables import INSTRUCTIONS_SCHEMA, SCENES_SCHEMA, write_table_atomic
from toolkit.executor import Executor
from toolkit.progress import progress_bar

log = logging.getLogger(__name__)


class ShardTask(Protocol):
    """What the engine needs of a task: which shard it belongs to and its order there."""

    @property
    def shard_index(self) -> int: ...

    @property
    def order(self) -> int: ...


@dataclass(frozen=True)
class SceneResult:
    """What one scene task hands back: its rows and where its time went (seconds of CPU work)."""

    shard_index: int
    order: int
    scene_rows: tuple[dict[str, Any], ...]
    instruction_rows: tuple[dict[str, Any], ...]
    timings_s: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class ShardPlan:
    index: int
    tasks: tuple[Any, ...]


def plan_shards(tasks: Sequence[ShardTask]) -> list[ShardPlan]:
    by_shard: dict[int, list[ShardTask]] = {}
    for task in tasks:
        by_shard.setdefault(task.shard_index, []).append(task)
    return [ShardPlan(index=k, tasks=tuple(by_shard[k])) for k in sorted(by_shard)]


def run_shards(
    root: Path,
    manifest: Manifest,
    plans: Sequence[ShardPlan],
    fn: Callable[[Any], SceneResult],
    executor: Executor,
    *,
    progress: bool = True,
    label: str = "scenes",
) -> dict[str, float]:
    """Run every task of the shards the manifest lacks; returns summed task timings (seconds)."""
    todo = [p for p in plans if shard_name(p.index) not in manifest.shard_names]
    for plan in todo:
        stale = shard_dir(root, plan.index)
        if stale.exists():
            log.info("removing incomplete shard %s", stale)
            shutil.rmtree(stale)
    expected = {p.index: len(p.tasks) for p in todo}
    total = sum(len(p.tasks) for p in plans)
    buffers: dict[int, list[SceneResult]] = {}
    timings: dict[str, float] = {}
    with _progress_bar(progress, label, total, total - sum(expected.values())) as advance:
        for result in executor.map_unordered(fn, _iter_tasks(todo)):
            buffer = buffers.setdefault(result.shard_index, [])
            buffer.append(result)
            for key, value in result.timings_s.items():
                timings[key] = timings.get(key, 0.0) + value
            advance()
            if len(buffer) == expected[result.shard_index]:
                _finish_shard(root, manifest, result.shard_index, buffers.pop(result.shard_index))
    manifest.complete = True
    manifest.save(root)
    return timings


def _iter_tasks(plans: Sequence[ShardPlan]) -> Iterator[Any]:
    for plan in plans:
        yield from plan.tasks


def _finish_shard(root: Path, manifest: Manifest, index: int, results: list[SceneResult]) -> None:
    results.sort(key=lambda r: r.order)
    scene_rows = [row for r in results for row in r.scene_rows]
    instruction_rows = [row for r in results for row in r.instruction_rows]
    folder = shard_dir(root, index)
    folder.mkdir(parents=True, exist_ok=True)
    write_table_atomic(folder / SCENES_TABLE, scene_rows, SCENES_SCHEMA)
    write_table_atomic(folder / INSTRUCTIONS_TABLE, instruction_rows, INSTRUCTIONS_SCHEMA)
    entry = ShardEntry(
        name=shard_name(index),
        scene_ids=tuple(r["scene_id"] for r in scene_rows),
        instructions=len(instruction_rows),
    )
    manifest.add_shard(entry, scene_rows, instruction_rows)
    manifest.save(root)
    log.info(
        "shard %s complete: %d scenes, %d instructions", entry.name, len(scene_rows), len(instruction_rows)
    )


@contextmanager
def _progress_bar(enabled: bool, label: str, total: int, completed: int) -> Iterator[Callable[[], None]]:
    """A rich progress bar (or nothing); yields the `advance()` to call once per finished task."""
    if not enabled:
        yield lambda: None
        return
    with progress_bar() as bar:
        task = bar.add_task(label, total=total, completed=completed)
        yield lambda: bar.advance(task)
