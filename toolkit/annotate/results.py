"""Label Studio results <-> the toolkit's labels, at Label Studio's boundary only.

Rectangles are in percent of the image (x, y = the top-left corner, rotation in degrees about it);
the toolkit's boxes are pixel xyxy. Spans: see `offsets.py`. Regions carry ids so that a relation
(`refers_to`) links a span to its box.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from toolkit.annotate import configs
from toolkit.annotate.offsets import from_label_studio, to_label_studio
from toolkit.annotate.schema import (
    BOX_LABELS,
    Box,
    CollectedLabel,
    LabeledBox,
    LabeledSpan,
    ReviewLabel,
)
from toolkit.errors import AnnotationError


def rectangle_value(box_xyxy: Sequence[float], width: int, height: int) -> dict[str, float]:
    """A pixel xyxy box as a Label Studio rectangle value (percent, unrotated)."""
    x0, y0, x1, y1 = (float(v) for v in box_xyxy)
    return {
        "x": 100.0 * x0 / width,
        "y": 100.0 * y0 / height,
        "width": 100.0 * (x1 - x0) / width,
        "height": 100.0 * (y1 - y0) / height,
        "rotation": 0.0,
    }


def box_from_rectangle(value: dict[str, Any], width: int, height: int) -> Box:
    """The pixel xyxy box of a Label Studio rectangle value (for a rotated one, the axis-aligned
    box around it), clipped to the image."""
    try:
        x, y = float(value["x"]) * width / 100.0, float(value["y"]) * height / 100.0
        w, h = float(value["width"]) * width / 100.0, float(value["height"]) * height / 100.0
        angle = math.radians(float(value.get("rotation") or 0.0))
    except (KeyError, TypeError, ValueError) as exc:
        raise AnnotationError(f"a rectangle without numeric x, y, width, height: {value!r}") from exc
    cos, sin = math.cos(angle), math.sin(angle)
    corners = [
        (x + dx * cos - dy * sin, y + dx * sin + dy * cos) for dx, dy in ((0, 0), (w, 0), (0, h), (w, h))
    ]
    xs, ys = [c[0] for c in corners], [c[1] for c in corners]
    return (
        max(0.0, min(xs)),
        max(0.0, min(ys)),
        min(float(width), max(xs)),
        min(float(height), max(ys)),
    )


# ---- predictions (what a push sends) --------------------------------------------------------------


def rectangle_result(
    region_id: str,
    label: str,
    box_xyxy: Sequence[float],
    image_size: tuple[int, int],
    *,
    from_name: str,
    to_name: str,
) -> dict[str, Any]:
    width, height = image_size
    return {
        "id": region_id,
        "from_name": from_name,
        "to_name": to_name,
        "type": "rectanglelabels",
        "original_width": width,
        "original_height": height,
        "image_rotation": 0,
        "value": {**rectangle_value(box_xyxy, width, height), "rectanglelabels": [label]},
    }


def review_result(label: ReviewLabel) -> list[dict[str, Any]]:
    """A review label as a Label Studio result list (what predictions and the tests send)."""
    out: list[dict[str, Any]] = []
    for k, box in enumerate(label.boxes):
        out.append(
            rectangle_result(
                f"b{k}",
                box.label,
                box.box_xyxy,
                label.image_size,
                from_name=configs.BOXES,
                to_name=configs.IMAGE,
            )
        )
    for k, span in enumerate(label.spans):
        start, end = to_label_studio(label.text, span.start, span.end)
        out.append(
            {
                "id": f"s{k}",
                "from_name": configs.ENTITIES,
                "to_name": configs.TEXT,
                "type": "labels",
                "value": {"start": start, "end": end, "text": span.text, "labels": [span.entity_type]},
            }
        )
        if span.box is not None:
            out.append(
                {
                    "type": "relation",
                    "from_id": f"s{k}",
                    "to_id": f"b{span.box}",
                    "direction": "right",
                    "labels": [configs.RELATION],
                }
            )
    choices = (
        (configs.CLASS, label.instruction_class),
        (configs.AMBIGUITY, label.ambiguity),
        (configs.OUTCOME, label.outcome),
    )
    for name, value in choices:
        if value is not None:
            out.append(
                {
                    "id": name,
                    "from_name": name,
                    "to_name": configs.TEXT,
                    "type": "choices",
                    "value": {"choices": [value]},
                }
            )
    return out


# ---- annotations (what a pull reads) --------------------------------------------------------------


def _one_label(item: dict[str, Any], key: str) -> str:
    labels = (item.get("value") or {}).get(key)
    if not isinstance(labels, list) or len(labels) != 1:
        raise AnnotationError(f"region {item.get('id')!r} needs exactly one label, has {labels!r}")
    return str(labels[0])


def _choice(items: list[dict[str, Any]], name: str) -> str | None:
    found = [i for i in items if i.get("from_name") == name and i.get("type") == "choices"]
    if not found:
        return None
    choices = (found[-1].get("value") or {}).get("choices")
    if not isinstance(choices, list) or len(choices) != 1:
        raise AnnotationError(f"{name} needs one choice, has {choices!r}")
    return str(choices[0])


def _image_size(item: dict[str, Any], fallback: tuple[int, int]) -> tuple[int, int]:
    width, height = item.get("original_width"), item.get("original_height")
    if width and height:
        return int(width), int(height)
    return fallback


def _boxes(
    items: list[dict[str, Any]], from_name: str, image_size: tuple[int, int]
) -> tuple[list[LabeledBox], dict[str, int]]:
    boxes: list[LabeledBox] = []
    ids: dict[str, int] = {}
    for item in items:
        if item.get("from_name") != from_name or item.get("type") != "rectanglelabels":
            continue
        label = _one_label(item, "rectanglelabels")
        if label not in BOX_LABELS:
            raise AnnotationError(f"box {item.get('id')!r} has unknown label {label!r}")
        width, height = _image_size(item, image_size)
        ids[str(item.get("id"))] = len(boxes)
        boxes.append(LabeledBox(label, box_from_rectangle(item.get("value") or {}, width, height)))
    return boxes, ids


def parse_review(items: Any, *, text: str, view: str, image_size: tuple[int, int]) -> ReviewLabel:
    """A review annotation's result list as a ReviewLabel; AnnotationError says what is malformed."""
    if not isinstance(items, list) or not all(isinstance(i, dict) for i in items):
        raise AnnotationError(f"a result must be a list of regions, got {type(items).__name__}")
    boxes, box_ids = _boxes(items, configs.BOXES, image_size)
    links = {str(i.get("from_id")): str(i.get("to_id")) for i in items if i.get("type") == "relation"}
    # A relation may be drawn from the box to the span as well.
    links.update({to: frm for frm, to in list(links.items()) if frm in box_ids and to not in links})
    spans = []
    for item in items:
        if item.get("from_name") != configs.ENTITIES or item.get("type") != "labels":
            continue
        value = item.get("value") or {}
        try:
            raw_start, raw_end = int(value["start"]), int(value["end"])
        except (KeyError, TypeError, ValueError):
            raise AnnotationError(
                f"span {item.get('id')!r} has no integer start and end: {value!r}"
            ) from None
        selected = value.get("text")
        start, end = from_label_studio(text, raw_start, raw_end, None if selected is None else str(selected))
        target = links.get(str(item.get("id")))
        spans.append(
            LabeledSpan(start, end, text[start:end], _one_label(item, "labels"), box_ids.get(target or ""))
        )
    return ReviewLabel(
        text=text,
        view=view,
        image_size=image_size,
        instruction_class=_choice(items, configs.CLASS),
        ambiguity=_choice(items, configs.AMBIGUITY),
        spans=tuple(sorted(spans, key=lambda s: (s.start, s.end))),
        boxes=tuple(boxes),
        outcome=_choice(items, configs.OUTCOME),
    )


def parse_collection(items: Any, *, image_sizes: dict[str, tuple[int, int]]) -> CollectedLabel:
    """A collection annotation: the written text and the src/dst boxes of the one view they are in."""
    if not isinstance(items, list) or not all(isinstance(i, dict) for i in items):
        raise AnnotationError(f"a result must be a list of regions, got {type(items).__name__}")
    written = [i for i in items if i.get("from_name") == configs.WRITTEN and i.get("type") == "textarea"]
    texts = [str(t) for i in written for t in (i.get("value") or {}).get("text", [])]
    if len(texts) != 1:
        raise AnnotationError(f"a collection annotation needs one written instruction, has {len(texts)}")
    by_view = {}
    for view, size in image_sizes.items():
        boxes, _ = _boxes(items, configs.view_boxes(view), size)
        if boxes:
            by_view[view] = boxes
    if len(by_view) > 1:
        raise AnnotationError(f"boxes in more than one view ({', '.join(by_view)}): mark one view")
    view, boxes = next(iter(by_view.items()), (next(iter(image_sizes)), []))
    return CollectedLabel(text=texts[0], view=view, image_size=image_sizes[view], boxes=tuple(boxes))
