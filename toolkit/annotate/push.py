"""`nametk annotate push`: a run's trials or a dataset's instructions as Label Studio tasks.

One project per (kind, run or dataset), found again by a marker line in its description, so a
push never makes a second project. One task per item, keyed by `nametk_key` in the task data (the
trial id, the instruction id, or `scene_id#slot`): pushing again updates a task whose data changed
and adds only the items that are new; it never duplicates. Predictions are kept one per task and
model version: an unchanged one stays, a changed one is replaced. Images are served by Label
Studio's local-files storage, so they must lie under the server's document root.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import quote

from toolkit.annotate.configs import COLLECTION_VIEWS, OUTCOME_OPTIONS, OUTCOME_PROMPT, config_for
from toolkit.annotate.connection import MARKER, Connection, Project
from toolkit.annotate.results import review_result
from toolkit.annotate.sources import (
    CollectionItem,
    ReviewItem,
    collection_items,
    dataset_items,
    run_items,
    source_id,
    source_kind,
)
from toolkit.errors import AnnotationError

log = logging.getLogger(__name__)

IMPORT_BATCH = 50
OUTCOME_QUESTION = (
    "Outcome (no physics judged this trial): success, or the first thing that went wrong, in the order "
    "listed (watch the trial's film with `nametk view`)"
)


@dataclass(frozen=True)
class PushReport:
    project_id: int
    project_title: str
    url: str
    created: int
    updated: int
    unchanged: int
    predictions: int

    @property
    def project_url(self) -> str:
        return f"{self.url}/projects/{self.project_id}/data"


def project_marker(kind: str, source: Path) -> str:
    return f"{MARKER} {kind} {source_id(source)}"


def find_project(connection: Connection, kind: str, source: Path) -> Project | None:
    return connection.find_project(project_marker(kind, source))


def ensure_project(connection: Connection, kind: str, source: Path) -> Project:
    """The project of (kind, source), made the first time; its labeling config kept current."""
    config = config_for(kind)
    marker = project_marker(kind, source)
    project = connection.find_project(marker)
    if project is None:
        what = "a run's trials" if source_kind(source) == "run" else "a dataset's instructions"
        description = f"nametk {kind} of {what}: {source}\n{marker}"
        return connection.create_project(
            title=f"{source.name} · {kind}"[:50], description=description, label_config=config
        )
    if project.label_config.strip() != config.strip():
        connection.update_config(project, config)
    return project


def file_url(path: Path, files_root: Path) -> str:
    """The local-files URL of `path`; AnnotationError when it lies outside the document root."""
    try:
        rel = path.resolve().relative_to(files_root.resolve())
    except ValueError:
        raise AnnotationError(
            f"{path} is outside the Label Studio document root {files_root}: start the server with "
            f"`nametk annotate serve --files-root` on a folder above it (or push with --files-root)"
        ) from None
    return "/data/local-files/?d=" + quote(rel.as_posix())


def review_task(item: ReviewItem, files_root: Path) -> dict[str, Any]:
    return {
        "nametk_key": item.key,
        "title": item.title,
        "text": item.text,
        "view": item.view,
        "image": file_url(item.image, files_root),
        "image_size": list(item.image_size),
        # Every review task has the fields the config reads; an empty list asks for no outcome.
        OUTCOME_OPTIONS: [{"value": o} for o in item.outcomes],
        OUTCOME_PROMPT: OUTCOME_QUESTION if item.outcomes else "",
        **item.meta,
    }


def collection_task(item: CollectionItem, files_root: Path) -> dict[str, Any]:
    images = {v: file_url(item.images[v], files_root) for v in COLLECTION_VIEWS}
    sizes = {v: list(item.image_sizes[v]) for v in COLLECTION_VIEWS}
    return {
        "nametk_key": item.key,
        "title": item.title,
        "scene_id": item.scene_id,
        "image_sizes": sizes,
        **images,
    }


def push(
    connection: Connection,
    source: Path,
    *,
    kind: str = "review",
    files_root: Path,
    per_scene: int = 1,
    progress: bool = True,
) -> PushReport:
    """Push `source` (a run folder or a dataset) into its project of `kind` ("review" or
    "collection": a dataset's table scenes, `per_scene` tasks each)."""
    source = Path(source).resolve()
    found = source_kind(source)
    if kind == "collection" and found != "dataset":
        raise AnnotationError(
            f"a collection project is made from a dataset's scenes; {source} is a run folder"
        )
    if kind == "collection":
        if per_scene < 1:
            raise AnnotationError(f"--per-scene must be at least 1, got {per_scene}")
        items: Sequence[ReviewItem | CollectionItem] = list(collection_items(source, per_scene=per_scene))
    else:
        items = list(run_items(source) if found == "run" else dataset_items(source))
    if not items:
        raise AnnotationError(f"{source} has nothing to push (no finished trials, or no instructions)")
    tasks = {
        i.key: (review_task(i, files_root) if isinstance(i, ReviewItem) else collection_task(i, files_root))
        for i in items
    }
    project = ensure_project(connection, kind, source)
    connection.ensure_local_storage(project, str(source))
    existing = {str(t["data"].get("nametk_key")): t for t in connection.tasks(project)}
    created, updated, unchanged = _sync_tasks(connection, project, tasks, existing, progress=progress)
    predictions = 0
    review = [i for i in items if isinstance(i, ReviewItem) and i.prediction is not None]
    if review:
        task_ids = {str(t["data"].get("nametk_key")): int(t["id"]) for t in connection.tasks(project)}
        predictions = _sync_predictions(connection, project, review, task_ids)
    return PushReport(project.id, project.title, connection.url, created, updated, unchanged, predictions)


def _batches(rows: list[dict[str, Any]], size: int) -> Iterable[list[dict[str, Any]]]:
    for start in range(0, len(rows), size):
        yield rows[start : start + size]


def _sync_tasks(
    connection: Connection,
    project: Project,
    tasks: dict[str, dict[str, Any]],
    existing: dict[str, dict[str, Any]],
    *,
    progress: bool,
) -> tuple[int, int, int]:
    from toolkit.progress import progress_bar

    new = [{"data": data} for key, data in tasks.items() if key not in existing]
    changed = [(existing[k]["id"], d) for k, d in tasks.items() if k in existing and existing[k]["data"] != d]
    unchanged = len(tasks) - len(new) - len(changed)
    with progress_bar() as bar:
        job = bar.add_task("pushed tasks", total=len(tasks), visible=progress)
        bar.advance(job, unchanged)
        for batch in _batches(new, IMPORT_BATCH):
            connection.import_tasks(project, batch)
            bar.advance(job, len(batch))
        for task_id, data in changed:
            connection.update_task(task_id, data)
            bar.advance(job, 1)
    return len(new), len(changed), unchanged


def _canonical(result: list[dict[str, Any]]) -> str:
    return json.dumps(result, sort_keys=True, ensure_ascii=False)


def _sync_predictions(
    connection: Connection, project: Project, items: list[ReviewItem], task_ids: dict[str, int]
) -> int:
    """Make each task hold exactly one prediction per model version, equal to the item's; the
    number added."""
    held: dict[tuple[int, str], list[dict[str, Any]]] = {}
    for p in connection.predictions(project):
        held.setdefault((p["task"], p["model_version"]), []).append(p)
    added = 0
    for item in items:
        assert item.prediction is not None
        task_id = task_ids[item.key]
        result = review_result(item.prediction)
        same = held.get((task_id, item.model_version), [])
        if len(same) == 1 and _canonical(same[0]["result"]) == _canonical(result):
            continue
        for old in same:
            connection.delete_prediction(old["id"])
        connection.create_prediction(
            task_id, model_version=item.model_version, result=result, score=item.score
        )
        added += 1
    return added
