"""Annotations as the evaluator's truth: where a person labelled a trial, `nametk evaluate` judges
it by their label instead of the simulator's.

`load_annotations` reads a run's review folder (by default `annotations/<run folder's name>/`
under the working directory, where `nametk annotate pull` writes it) and picks one annotator per
trial: the one given, else the main annotator (who labelled the most trials; ties by name),
falling back to the next where the main one did not label a trial. The others remain for
`nametk annotate agreement`.

`annotated` turns a trial's spec and true boxes into the annotated ones: the class, the ambiguity
and the phrases (when the person marked any) come from the label; each drawn target box (src,
dst, object_to_be_named) becomes the intended object's box in the instruction's view. A drawn box
is the object of the simulator whose visible box it overlaps best with IoU > 0.5 (its box is then
replaced by the drawn one); a box over no known object becomes an object of its own.
"""

from __future__ import annotations

import dataclasses
import logging
from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

from toolkit.annotate.pull import default_out
from toolkit.annotate.schema import LabeledBox, ReviewLabel
from toolkit.annotate.sources import source_id
from toolkit.annotate.store import read_store
from toolkit.boxes import iou_xyxy
from toolkit.errors import AnnotationError
from toolkit.evaluate.grounding import IOU_THRESHOLD

if TYPE_CHECKING:
    from toolkit.evaluate.replay import ReplayConfig
    from toolkit.sim.render import ViewTruth
    from toolkit.trials.records import TrialSpec

log = logging.getLogger(__name__)

GT_PREFIX = "annotation:"
_C = TypeVar("_C", bound="ReplayConfig")


@dataclasses.dataclass(frozen=True)
class TrialAnnotation:
    trial_id: str
    annotator: str
    revision: int
    label: ReviewLabel

    @property
    def gt_source(self) -> str:
        """What the evaluator's `gt_source` column says of a trial judged by this label."""
        return f"{GT_PREFIX}{self.annotator}"


def default_annotations_dir(run_dir: Path) -> Path:
    return default_out(run_dir)


def load_annotations(
    run_dir: Path, annotations_dir: Path | None = None, *, annotator: str | None = None
) -> dict[str, TrialAnnotation]:
    """trial id -> the annotation that judges it (see the module docstring). Without
    `annotations_dir`, the default folder is read if it exists and belongs to this run ({} else);
    a folder given explicitly must belong to this run."""
    explicit = annotations_dir is not None
    folder = Path(annotations_dir) if annotations_dir is not None else default_annotations_dir(run_dir)
    if not explicit and not folder.is_dir():
        return {}
    store = read_store(folder)
    expected = source_id(Path(run_dir))
    if store.kind != "review" or store.manifest.get("source") != expected:
        message = (
            f"{folder} holds the {store.kind} annotations of {store.manifest.get('source')}, not the review "
            f"annotations of {expected}"
        )
        if explicit:
            raise AnnotationError(message)
        log.warning("%s; judging by the simulator's truth", message)
        return {}
    latest = store.latest()
    counts = Counter(a for by in latest.values() for a in by)
    if annotator is not None and annotator not in counts:
        raise AnnotationError(
            f"{folder} has no annotations by {annotator!r} (it has: {', '.join(sorted(counts))})"
        )
    ranked = sorted(counts, key=lambda a: (a != annotator, -counts[a], a))
    out = {}
    for key, by in latest.items():
        chosen = next(a for a in ranked if a in by)
        rev = by[chosen]
        if isinstance(rev.label, ReviewLabel):
            out[key] = TrialAnnotation(key, chosen, rev.revision, rev.label)
    return out


def annotated(
    spec: TrialSpec, truths: dict[str, ViewTruth], annotation: TrialAnnotation
) -> tuple[TrialSpec, dict[str, ViewTruth]]:
    """The spec and true boxes of a trial as the annotation has them (see the module docstring)."""
    from toolkit.sim.render import ObjectBox, ViewTruth

    label = annotation.label
    instruction = dict(spec.instruction)
    if label.text != instruction["text"]:
        raise AnnotationError(
            f"the annotation of {spec.trial_id} by {annotation.annotator} is about {label.text!r}, "
            f"but the trial's instruction is {instruction['text']!r}"
        )
    view = str(instruction["view"])
    truth = truths.get(view)
    boxes = {b.index: b for b in (truth.boxes if truth is not None else ())}

    def object_of(drawn: LabeledBox) -> int:
        scored = sorted(((iou_xyxy(drawn.box_xyxy, b.box_xyxy), i) for i, b in boxes.items()), reverse=True)
        index = scored[0][1] if scored and scored[0][0] > IOU_THRESHOLD else max(boxes, default=-1) + 1
        held = boxes.get(index)
        boxes[index] = ObjectBox(
            index=index,
            catalog_id=held.catalog_id if held else "",
            box_xyxy=drawn.box_xyxy,
            visible_px=held.visible_px if held else 0,
            visible_fraction=held.visible_fraction if held else 1.0,
        )
        return index

    drawn = {id(b): object_of(b) for b in label.boxes if b.label != "candidate"}
    roles = {"src": "src_index", "dst": "dst_index", "object_to_be_named": "named_index"}
    for role, key in roles.items():
        target = label.target(role)
        if target is not None:
            instruction[key] = drawn[id(target)]
    if label.instruction_class is not None:
        instruction["instruction_class"] = label.instruction_class
    if label.ambiguity is not None:
        instruction["ambiguity"] = label.ambiguity
    if label.spans:
        instruction["spans"] = [_span(s, label, drawn, instruction) for s in label.spans]
        names = [s.text for s in label.spans if s.entity_type == "name"]
        instruction["name"] = names[0] if names else None
    out_truths = dict(truths)
    mask = truth.instance_mask if truth is not None else None
    import numpy as np

    out_truths[view] = ViewTruth(
        view,
        mask if mask is not None else np.zeros((0, 0), np.uint8),
        tuple(sorted(boxes.values(), key=lambda b: b.index)),
    )
    return dataclasses.replace(spec, instruction=instruction), out_truths


def _span(
    span: object, label: ReviewLabel, drawn: dict[int, int], instruction: dict[str, object]
) -> dict[str, object]:
    from toolkit.annotate.schema import LabeledSpan

    assert isinstance(span, LabeledSpan)
    index: object = None
    if span.box is not None and label.boxes[span.box].label != "candidate":
        index = drawn[id(label.boxes[span.box])]
    elif span.entity_type in ("src", "dst"):
        index = instruction.get(f"{span.entity_type}_index")
    elif (
        span.entity_type in ("object_to_be_named", "name")
        and instruction.get("instruction_class") == "naming-object"
    ):
        index = instruction.get("named_index")
    return {
        "start": span.start,
        "end": span.end,
        "entity_type": span.entity_type,
        "object_index": index,
        "candidates": [],
    }


def with_annotations(config: _C, run_dir: Path) -> _C:
    """`config` (a ReplayConfig) with the review folder that judges `run_dir`: the one it names
    (checked to belong to the run), else the default folder when it exists and belongs to it."""
    if config.annotations_dir:
        load_annotations(run_dir, Path(config.annotations_dir))
        return config
    folder = default_annotations_dir(run_dir)
    if folder.is_dir() and load_annotations(run_dir):
        return dataclasses.replace(config, annotations_dir=str(folder.resolve()))
    return config


def people_count(gt_sources: list[str], folder: str) -> dict[str, object]:
    """What metrics.json says of the annotations: how many trials people's labels judged, by whom."""
    by = Counter(s[len(GT_PREFIX) :] for s in gt_sources if str(s).startswith(GT_PREFIX))
    return {"trials": sum(by.values()), "by_annotator": dict(sorted(by.items())), "folder": folder}
