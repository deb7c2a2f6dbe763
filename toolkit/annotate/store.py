"""An annotations folder (`annotations/<run>/`): what pulls wrote, never rewritten.

    manifest.json        schema version, kind, the run or dataset it belongs to, the project, each pull
    <annotator>.jsonl    one line per revision (`schema.Revision`), appended in pull order
    collected.jsonl      collection projects: the latest instructions as rows for `nametk data import`

Each annotator has a file of their own, so people are kept apart. A pull appends a revision only
for an annotation that is new or whose label changed since its last revision; earlier lines are
copied unchanged (every write goes to a temporary file renamed into place), so nothing pulled
before is lost, and an annotation deleted in Label Studio stays here.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from toolkit.annotate.schema import SCHEMA_VERSION, Label, Revision
from toolkit.errors import AnnotationError

MANIFEST = "manifest.json"
COLLECTED = "collected.jsonl"
_UNSAFE = re.compile(r"[^A-Za-z0-9._@+-]")


@dataclass(frozen=True)
class Candidate:
    """A label as pulled, before it is filed as a revision."""

    key: str
    annotator: str
    kind: str
    label: Label
    source: dict[str, Any]


@dataclass
class AddReport:
    new: int = 0
    revised: int = 0
    unchanged: int = 0
    annotators: set[str] = field(default_factory=set)


def annotator_file(annotator: str) -> str:
    return _UNSAFE.sub("_", annotator) + ".jsonl"


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


class AnnotationStore:
    """One annotations folder; `open_store` makes or opens it for one run or dataset."""

    def __init__(self, root: Path, manifest: dict[str, Any]) -> None:
        self.root = Path(root)
        self.manifest = manifest

    @property
    def kind(self) -> str:
        return str(self.manifest["kind"])

    def revisions(self) -> list[Revision]:
        out: list[Revision] = []
        for path in sorted(self.root.glob("*.jsonl")):
            if path.name == COLLECTED:
                continue
            for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
                if not line.strip():
                    continue
                try:
                    raw = json.loads(line)
                except ValueError as exc:
                    raise AnnotationError(f"{path}: line {number} is not JSON: {exc}") from None
                out.append(Revision.from_dict(raw, where=f"{path}:{number}"))
        return out

    def latest(self) -> dict[str, dict[str, Revision]]:
        """item key -> annotator -> that annotator's latest revision of the item."""
        out: dict[str, dict[str, Revision]] = {}
        for rev in self.revisions():
            held = out.setdefault(rev.key, {}).get(rev.annotator)
            if held is None or rev.revision > held.revision:
                out[rev.key][rev.annotator] = rev
        return out

    def add(self, candidates: list[Candidate]) -> AddReport:
        """File each candidate as a new revision where it is new or changed (see the module docstring)."""
        report = AddReport()
        existing = self.revisions()
        per_file: dict[str, list[str]] = {}
        stamp = datetime.now(UTC).isoformat(timespec="seconds")
        for cand in candidates:
            report.annotators.add(cand.annotator)
            mine = [r for r in existing if r.key == cand.key and r.annotator == cand.annotator]
            same_annotation = [r for r in mine if r.annotation_id == cand.source.get("annotation")]
            if same_annotation and same_annotation[-1].label == cand.label:
                report.unchanged += 1
                continue
            rev = Revision(
                key=cand.key,
                annotator=cand.annotator,
                revision=max((r.revision for r in mine), default=0) + 1,
                kind=cand.kind,
                label=cand.label,
                source=cand.source,
                pulled_at=stamp,
            )
            existing.append(rev)
            if same_annotation:
                report.revised += 1
            else:
                report.new += 1
            per_file.setdefault(annotator_file(cand.annotator), []).append(
                json.dumps(rev.to_dict(), ensure_ascii=False, sort_keys=True)
            )
        for name, lines in per_file.items():
            path = self.root / name
            before = path.read_text(encoding="utf-8") if path.exists() else ""
            if before and not before.endswith("\n"):
                before += "\n"
            _write_atomic(path, before + "\n".join(lines) + "\n")
        if per_file:  # it holds revisions of this version now: older toolkits refuse it by its manifest
            self.manifest["schema_version"] = SCHEMA_VERSION
        self.manifest.setdefault("pulls", []).append(
            {"at": stamp, "new": report.new, "revised": report.revised, "unchanged": report.unchanged}
        )
        self.save_manifest()
        return report

    def save_manifest(self) -> None:
        _write_atomic(self.root / MANIFEST, json.dumps(self.manifest, indent=1, ensure_ascii=False) + "\n")

    def write_collected(self, rows: list[dict[str, Any]]) -> Path:
        path = self.root / COLLECTED
        _write_atomic(path, "".join(json.dumps(r, ensure_ascii=False, sort_keys=True) + "\n" for r in rows))
        return path


def read_store(root: Path) -> AnnotationStore:
    """An existing annotations folder; AnnotationError when it is not one."""
    path = Path(root) / MANIFEST
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise AnnotationError(
            f"{root} is not an annotations folder (no {MANIFEST}; `nametk annotate pull` writes one)"
        ) from None
    except ValueError as exc:
        raise AnnotationError(f"{path} is not JSON: {exc}") from None
    if int(manifest.get("schema_version", 0)) > SCHEMA_VERSION:
        raise AnnotationError(
            f"{root} was written with annotation schema {manifest.get('schema_version')}; this toolkit reads "
            f"up to {SCHEMA_VERSION} (update naming-toolkit)"
        )
    return AnnotationStore(Path(root), manifest)


def open_store(
    root: Path, *, kind: str, source: str, source_path: str, project: dict[str, Any]
) -> AnnotationStore:
    """The annotations folder of (kind, source), made the first time. AnnotationError when the folder
    already holds another run's or dataset's annotations (they are never mixed)."""
    root = Path(root)
    if (root / MANIFEST).exists():
        store = read_store(root)
        if store.manifest.get("source") != source or store.kind != kind:
            raise AnnotationError(
                f"{root} holds the {store.kind} annotations of {store.manifest.get('source')}, "
                f"not the {kind} "
                f"annotations of {source}: pull into another folder with --out"
            )
        store.manifest["project"] = project
        return store
    root.mkdir(parents=True, exist_ok=True)
    manifest = {
        "schema_version": SCHEMA_VERSION,
        "kind": kind,
        "source": source,
        "source_path": source_path,
        "project": project,
        "pulls": [],
    }
    store = AnnotationStore(root, manifest)
    store.save_manifest()
    return store
