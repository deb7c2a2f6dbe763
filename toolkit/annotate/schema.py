"""The schema of what `nametk annotate pull` writes (version 2; annotations/SCHEMA.md documents it).

A pull writes one revision per (item, annotator, Label Studio annotation) whenever that annotation
is new or changed; revisions are never rewritten. A revision holds one label:

- `ReviewLabel` (review projects): the instruction class, the ambiguity, the typed spans as Python
  character offsets `[start, end)`, and boxes as pixel `xyxy` floats in the image of `view`
  (`image_size` = width, height), each span linked to at most one box (Label Studio's `refers_to`
  relation). The boxes labelled `src`, `dst`, `object_to_be_named` are the intended targets (for
  an ambiguous instruction, the annotator's guess); `candidate` boxes are other objects the
  phrase could mean.
  A trial nobody judged (imported from a real robot) also gets its `outcome`: "success" or the
  failure kind, one of the toolkit's reasons (`OUTCOMES`).
- `CollectedLabel` (collection projects): an instruction written by the annotator for a scene,
  and its `src` / `dst` boxes in the view it was written for.

Fields a person left empty are None (class, ambiguity): the evaluator then keeps the
simulator's value for them. An imported trial without an outcome has SR unknown wherever its robot
acted.

Versions: 1 had no `outcome`; a version-1 revision reads as one whose outcome was not marked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from toolkit.errors import AnnotationError
from toolkit.language.records import AMBIGUITY_LABELS, ENTITY_TYPES, INSTRUCTION_CLASSES

SCHEMA_VERSION = 2
SUCCESS = "success"
# The failure kinds a person may mark, in pipeline order: the reasons of the toolkit's judges
# (`toolkit.trials.manipulation.judge_manipulation`, `toolkit.trials.naming._verdict`; the schema
# test checks that they agree).
MANIPULATION_FAILURES = (
    "wrong class",
    "wrong phrases",
    "wrong box",
    "naming failed earlier",
    "wrong match",
    "grasp failed",
    "place failed",
)
NAMING_FAILURES = ("wrong class", "no name", "wrong name", "no box", "wrong object")
OUTCOMES = (SUCCESS, *dict.fromkeys((*MANIPULATION_FAILURES, *NAMING_FAILURES)))


def outcomes_of(kind: str) -> tuple[str, ...]:
    """The outcomes a person may mark for a trial of `kind` ("naming" or "manipulation")."""
    return (SUCCESS, *(NAMING_FAILURES if kind == "naming" else MANIPULATION_FAILURES))

TARGET_ROLES = ("src", "dst", "object_to_be_named")
BOX_LABELS = (*TARGET_ROLES, "candidate")
COLLECTED_ROLES = ("src", "dst")
KINDS = ("review", "collection")

Box = tuple[float, float, float, float]


def _box(raw: Any, where: str) -> Box:
    try:
        x0, y0, x1, y1 = (float(v) for v in raw)
    except (TypeError, ValueError):
        raise AnnotationError(f"{where}: box {raw!r} is not four numbers") from None
    if not all(math.isfinite(v) for v in (x0, y0, x1, y1)) or x1 <= x0 or y1 <= y0:
        raise AnnotationError(f"{where}: box {raw!r} is not an xyxy box with x1 > x0 and y1 > y0")
    # Rounded once here, so a label read back from disk equals the one pulled.
    return (round(x0, 3), round(y0, 3), round(x1, 3), round(y1, 3))


@dataclass(frozen=True)
class LabeledBox:
    """A box a person drew: `label` in BOX_LABELS, `box_xyxy` in pixels of the label's image."""

    label: str
    box_xyxy: Box

    def __post_init__(self) -> None:
        if self.label not in BOX_LABELS:
            raise AnnotationError(f"unknown box label {self.label!r} (known: {', '.join(BOX_LABELS)})")
        object.__setattr__(self, "box_xyxy", _box(self.box_xyxy, f"{self.label} box"))

    def to_dict(self) -> dict[str, Any]:
        return {"label": self.label, "box_xyxy": list(self.box_xyxy)}

    @classmethod
    def from_dict(cls, raw: dict[str, Any]) -> LabeledBox:
        return cls(label=str(raw["label"]), box_xyxy=tuple(raw["box_xyxy"]))  # type: ignore[arg-type]


@dataclass(frozen=True)
class LabeledSpan:
    """A typed phrase: Python offsets `[start, end)`, its text, and the index of its box in the
    label's `boxes` (None when it is linked to none)."""

    start: int
    end: int
    text: str
    entity_type: str
    box: int | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "start": self.start,
            "end": self.end,
            "text": self.text,
            "entity_type": self.entity_type,
            "box": self.box,
        }

    @classmethod
    def from_dict(cls, raw: dict[str, Any]) -> LabeledSpan:
        box = raw.get("box")
        return cls(
            start=int(raw["start"]),
            end=int(raw["end"]),
            text=str(raw["text"]),
            entity_type=str(raw["entity_type"]),
            box=None if box is None else int(box),
        )


def _image_size(raw: Any) -> tuple[int, int]:
    width, height = (int(v) for v in raw)
    if width <= 0 or height <= 0:
        raise AnnotationError(f"image size {raw!r} is not positive")
    return width, height


@dataclass(frozen=True)
class ReviewLabel:
    """One person's reading of one instruction (see the module docstring)."""

    text: str
    view: str
    image_size: tuple[int, int]
    instruction_class: str | None
    ambiguity: str | None
    spans: tuple[LabeledSpan, ...] = ()
    boxes: tuple[LabeledBox, ...] = ()
    outcome: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "image_size", _image_size(self.image_size))
        if self.outcome is not None and self.outcome not in OUTCOMES:
            raise AnnotationError(f"unknown outcome {self.outcome!r} (known: {', '.join(OUTCOMES)})")
        if self.instruction_class is not None and self.instruction_class not in INSTRUCTION_CLASSES:
            raise AnnotationError(
                f"unknown instruction class {self.instruction_class!r} "
                f"(known: {', '.join(INSTRUCTION_CLASSES)})"
            )
        if self.ambiguity is not None and self.ambiguity not in AMBIGUITY_LABELS:
            raise AnnotationError(
                f"unknown ambiguity {self.ambiguity!r} (known: {', '.join(AMBIGUITY_LABELS)})"
            )
        for span in self.spans:
            if span.entity_type not in ENTITY_TYPES:
                raise AnnotationError(
                    f"span {span.text!r} has unknown entity type {span.entity_type!r} "
                    f"(known: {', '.join(ENTITY_TYPES)})"
                )
            if (
                not 0 <= span.start < span.end <= len(self.text)
                or self.text[span.start : span.end] != span.text
            ):
                raise AnnotationError(
                    f"span [{span.start}, {span.end}) {span.text!r} does not match the text {self.text!r}"
                )
            if span.box is not None and not 0 <= span.box < len(self.boxes):
                raise AnnotationError(f"span {span.text!r} refers to box {span.box}, which does not exist")
        for role in TARGET_ROLES:
            if sum(b.label == role for b in self.boxes) > 1:
                raise AnnotationError(f"more than one {role} box: mark one target per role")

    def target(self, role: str) -> LabeledBox | None:
        """The box of an intended target role (src, dst, object_to_be_named), if drawn."""
        return next((b for b in self.boxes if b.label == role), None)

    @property
    def candidates(self) -> tuple[LabeledBox, ...]:
        return tuple(b for b in self.boxes if b.label == "candidate")

    @property
    def target_guessed(self) -> bool:
        """The targets are the annotator's guess: the instruction is ambiguous and a target is drawn."""
        return self.ambiguity not in (None, "unambiguous") and any(self.target(r) for r in TARGET_ROLES)

    def to_dict(self) -> dict[str, Any]:
        return {
            "text": self.text,
            "view": self.view,
            "image_size": list(self.image_size),
            "instruction_class": self.instruction_class,
            "ambiguity": self.ambiguity,
            "spans": [s.to_dict() for s in self.spans],
            "boxes": [b.to_dict() for b in self.boxes],
            "target_guessed": self.target_guessed,
            "outcome": self.outcome,
        }

    @classmethod
    def from_dict(cls, raw: dict[str, Any]) -> ReviewLabel:
        return cls(
            text=str(raw["text"]),
            view=str(raw.get("view", "")),
            image_size=tuple(raw["image_size"]),  # type: ignore[arg-type]
            instruction_class=raw.get("instruction_class"),
            ambiguity=raw.get("ambiguity"),
            spans=tuple(LabeledSpan.from_dict(s) for s in raw.get("spans", ())),
            boxes=tuple(LabeledBox.from_dict(b) for b in raw.get("boxes", ())),
            outcome=raw.get("outcome"),  # absent in version 1
        )


@dataclass(frozen=True)
class CollectedLabel:
    """An instruction a person wrote for a scene, with its src and dst boxes in `view`."""

    text: str
    view: str
    image_size: tuple[int, int]
    boxes: tuple[LabeledBox, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "image_size", _image_size(self.image_size))
        if not self.text.strip():
            raise AnnotationError("the written instruction is empty")
        for box in self.boxes:
            if box.label not in COLLECTED_ROLES:
                raise AnnotationError(f"a collected instruction marks src and dst only, not {box.label!r}")
        for role in COLLECTED_ROLES:
            if sum(b.label == role for b in self.boxes) > 1:
                raise AnnotationError(f"more than one {role} box: mark one target per role")

    def target(self, role: str) -> LabeledBox | None:
        return next((b for b in self.boxes if b.label == role), None)

    def to_dict(self) -> dict[str, Any]:
        return {
            "text": self.text,
            "view": self.view,
            "image_size": list(self.image_size),
            "boxes": [b.to_dict() for b in self.boxes],
        }

    @classmethod
    def from_dict(cls, raw: dict[str, Any]) -> CollectedLabel:
        return cls(
            text=str(raw["text"]),
            view=str(raw["view"]),
            image_size=tuple(raw["image_size"]),  # type: ignore[arg-type]
            boxes=tuple(LabeledBox.from_dict(b) for b in raw.get("boxes", ())),
        )


Label = ReviewLabel | CollectedLabel


@dataclass(frozen=True)
class Revision:
    """One pulled state of one Label Studio annotation: `key` is the item (a trial id, an
    instruction id, or `scene_id#slot` of a collection task); `revision` counts from 1 per
    (key, annotator); `source` says where in Label Studio it came from (url, project, task,
    annotation, updated_at: never a token)."""

    key: str
    annotator: str
    revision: int
    kind: str
    label: Label
    source: dict[str, Any] = field(default_factory=dict)
    pulled_at: str = ""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise AnnotationError(f"unknown annotation kind {self.kind!r} (known: {', '.join(KINDS)})")

    @property
    def annotation_id(self) -> int | None:
        value = self.source.get("annotation")
        return None if value is None else int(value)

    def to_dict(self) -> dict[str, Any]:
        return {
            "schema_version": SCHEMA_VERSION,
            "key": self.key,
            "annotator": self.annotator,
            "revision": self.revision,
            "kind": self.kind,
            "label": self.label.to_dict(),
            "source": dict(self.source),
            "pulled_at": self.pulled_at,
        }

    @classmethod
    def from_dict(cls, raw: dict[str, Any], *, where: str = "") -> Revision:
        version = raw.get("schema_version")
        if not isinstance(version, int) or version > SCHEMA_VERSION or version < 1:
            raise AnnotationError(
                f"{where}: annotation schema version {version!r}; this toolkit reads 1 to {SCHEMA_VERSION}"
            )
        try:
            kind = str(raw["kind"])
            label_cls = ReviewLabel if kind == "review" else CollectedLabel
            return cls(
                key=str(raw["key"]),
                annotator=str(raw["annotator"]),
                revision=int(raw["revision"]),
                kind=kind,
                label=label_cls.from_dict(raw["label"]),
                source=dict(raw.get("source", {})),
                pulled_at=str(raw.get("pulled_at", "")),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise AnnotationError(
                f"{where}: not an annotation revision ({type(exc).__name__}: {exc})"
            ) from exc
