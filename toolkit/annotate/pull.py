"""`nametk annotate pull`: a project's annotations into an annotations folder (see store.py).

The whole export is read and checked before anything is written: a malformed annotation (a span
whose offsets do not hold its text, a rectangle without numbers, an unknown label) is an
AnnotationError naming its task and annotation, and the folder stays as it was. Annotations are
filed per annotator (their Label Studio email); cancelled (skipped) annotations are left out.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from toolkit.annotate.connection import Connection
from toolkit.annotate.push import find_project
from toolkit.annotate.results import parse_collection, parse_review
from toolkit.annotate.sources import source_id
from toolkit.annotate.store import Candidate, open_store
from toolkit.errors import AnnotationError

_MAX_REPORTED = 10


@dataclass(frozen=True)
class PullReport:
    out_dir: Path
    tasks: int
    annotations: int
    new: int
    revised: int
    unchanged: int
    annotators: tuple[str, ...]
    collected: Path | None = None
    collected_rows: int = 0
    skipped: tuple[str, ...] = ()


def default_out(source: Path) -> Path:
    """annotations/<name of the run or dataset>, under the working directory."""
    return Path("annotations") / Path(source).resolve().name


def pull(connection: Connection, source: Path, *, kind: str = "review", out_dir: Path) -> PullReport:
    source = Path(source).resolve()
    project = find_project(connection, kind, source)
    if project is None:
        raise AnnotationError(
            f"Label Studio at {connection.url} has no {kind} project for {source}: push it first "
            f"(`nametk annotate push {source}`)"
        )
    export = connection.export(project)
    users = connection.users()
    where = f"the export of project {project.id} at {connection.url}"
    candidates, tasks = read_export(
        export, kind=kind, users=users, where=where, source={"url": connection.url, "project": project.id}
    )
    store = open_store(
        out_dir,
        kind=kind,
        source=source_id(source),
        source_path=str(source),
        project={"url": connection.url, "id": project.id, "title": project.title},
    )
    added = store.add(candidates)
    collected: Path | None = None
    rows = 0
    skipped: tuple[str, ...] = ()
    if kind == "collection":
        from toolkit.annotate.collection import collected_rows

        found, skipped_list = collected_rows(store, source)
        collected, rows, skipped = store.write_collected(found), len(found), tuple(skipped_list)
    return PullReport(
        out_dir=Path(out_dir),
        tasks=tasks,
        annotations=len(candidates),
        new=added.new,
        revised=added.revised,
        unchanged=added.unchanged,
        annotators=tuple(sorted(added.annotators)),
        collected=collected,
        collected_rows=rows,
        skipped=skipped,
    )


def _annotator(raw: Any, users: dict[int, str]) -> str:
    if isinstance(raw, dict):
        return str(raw.get("email") or users.get(int(raw.get("id", 0)), f"user-{raw.get('id')}"))
    try:
        return users.get(int(raw), f"user-{raw}")
    except (TypeError, ValueError):
        raise AnnotationError(f"completed_by is {raw!r}, not a user") from None


def read_export(
    export: Any, *, kind: str, users: dict[int, str], where: str, source: dict[str, Any]
) -> tuple[list[Candidate], int]:
    """Every annotation of a JSON export as a Candidate, and the number of tasks; AnnotationError
    listing each malformed task or annotation (nothing is returned then)."""
    if not isinstance(export, list):
        raise AnnotationError(f"{where} is not a list of tasks (got {type(export).__name__})")
    out: list[Candidate] = []
    problems: list[str] = []
    for task in export:
        if not isinstance(task, dict) or not isinstance(task.get("data"), dict):
            problems.append(f"an entry that is not a task: {str(task)[:80]!r}")
            continue
        data, task_id = task["data"], task.get("id")
        key = data.get("nametk_key")
        if not key:
            continue  # a task nametk did not push
        for ann in task.get("annotations") or []:
            if not isinstance(ann, dict) or ann.get("was_cancelled"):
                continue
            try:
                label = _label(kind, data, ann.get("result"))
                annotator = _annotator(ann.get("completed_by"), users)
            except (AnnotationError, KeyError, TypeError, ValueError) as exc:
                problems.append(f"task {task_id} ({key}), annotation {ann.get('id')}: {exc}")
                continue
            out.append(
                Candidate(
                    key=str(key),
                    annotator=annotator,
                    kind=kind,
                    label=label,
                    source={
                        **source,
                        "task": task_id,
                        "annotation": ann.get("id"),
                        "updated_at": ann.get("updated_at"),
                    },
                )
            )
    if problems:
        more = f" (and {len(problems) - _MAX_REPORTED} more)" if len(problems) > _MAX_REPORTED else ""
        raise AnnotationError(
            f"{where}: {len(problems)} malformed annotation(s), nothing pulled: "
            + "; ".join(problems[:_MAX_REPORTED])
            + more
        )
    return out, len(export)


def _label(kind: str, data: dict[str, Any], result: Any) -> Any:
    if kind == "review":
        width, height = data["image_size"]
        return parse_review(
            result,
            text=str(data["text"]),
            view=str(data.get("view", "")),
            image_size=(int(width), int(height)),
        )
    sizes = {v: (int(s[0]), int(s[1])) for v, s in data["image_sizes"].items()}
    return parse_collection(result, image_sizes=sizes)
