"""Agreement between annotators (Label Studio's community edition computes none).

Over the items that several annotators labelled (each one's latest revision):
- instruction class and ambiguity: Cohen's kappa for two annotators, Fleiss' kappa for more
  (over the items every one of them labelled);
- spans: F1 of exact (start, end, entity type) matches, pooled over items and annotator pairs;
- boxes: IoU of the same target role drawn by both, its mean and the share above 0.5.
A kappa is None where it is undefined (fewer than two items, or one category everywhere).
"""

from __future__ import annotations

import itertools
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from toolkit.annotate.schema import TARGET_ROLES, ReviewLabel
from toolkit.annotate.store import AnnotationStore
from toolkit.boxes import iou_xyxy
from toolkit.errors import AnnotationError
from toolkit.evaluate.grounding import IOU_THRESHOLD


def cohen_kappa(a: Sequence[str], b: Sequence[str]) -> float | None:
    """Cohen's kappa of two raters' labels of the same items."""
    if len(a) != len(b):
        raise ValueError("two raters must label the same items")
    n = len(a)
    if n < 2:
        return None
    observed = sum(x == y for x, y in zip(a, b, strict=True)) / n
    ca, cb = Counter(a), Counter(b)
    expected = sum(ca[k] * cb[k] for k in ca) / (n * n)
    if expected >= 1.0:
        return None
    return (observed - expected) / (1.0 - expected)


def fleiss_kappa(counts: Sequence[Sequence[int]]) -> float | None:
    """Fleiss' kappa of an items x categories table of rating counts (the same raters per item)."""
    if len(counts) < 2:
        return None
    raters = {sum(row) for row in counts}
    if len(raters) != 1 or next(iter(raters)) < 2:
        raise ValueError("every item needs the same number (at least 2) of ratings")
    n = next(iter(raters))
    items = len(counts)
    agreement = sum((sum(c * c for c in row) - n) / (n * (n - 1)) for row in counts) / items
    shares = [sum(row[j] for row in counts) / (items * n) for j in range(len(counts[0]))]
    expected = sum(p * p for p in shares)
    if expected >= 1.0:
        return None
    return (agreement - expected) / (1.0 - expected)


def kappa(ratings: dict[str, dict[str, str]]) -> dict[str, Any]:
    """Kappa of item -> annotator -> category: Cohen for two annotators, Fleiss for more."""
    annotators = sorted({a for by in ratings.values() for a in by})
    full = [by for by in ratings.values() if len(by) == len(annotators)]
    if len(annotators) < 2:
        return {"method": None, "kappa": None, "items": 0, "annotators": len(annotators)}
    if len(annotators) == 2:
        a, b = annotators
        value = cohen_kappa([by[a] for by in full], [by[b] for by in full])
        return {"method": "cohen", "kappa": value, "items": len(full), "annotators": 2}
    categories = sorted({c for by in full for c in by.values()})
    table = [[Counter(by.values())[c] for c in categories] for by in full]
    return {
        "method": "fleiss",
        "kappa": fleiss_kappa(table) if table else None,
        "items": len(full),
        "annotators": len(annotators),
    }


def span_f1(labels: Sequence[ReviewLabel]) -> dict[str, Any]:
    """Exact-match span F1 pooled over every pair of the labels of one item."""
    matched = total = 0
    for x, y in itertools.combinations(labels, 2):
        sx = {(s.start, s.end, s.entity_type) for s in x.spans}
        sy = {(s.start, s.end, s.entity_type) for s in y.spans}
        matched += 2 * len(sx & sy)
        total += len(sx) + len(sy)
    return {"matched": matched, "total": total}


def box_ious(labels: Sequence[ReviewLabel]) -> list[float]:
    out = []
    for x, y in itertools.combinations(labels, 2):
        for role in TARGET_ROLES:
            bx, by = x.target(role), y.target(role)
            if bx is not None and by is not None:
                out.append(iou_xyxy(bx.box_xyxy, by.box_xyxy))
    return out


@dataclass(frozen=True)
class Agreement:
    items: int
    annotators: tuple[str, ...]
    instruction_class: dict[str, Any]
    ambiguity: dict[str, Any]
    spans: dict[str, Any]
    boxes: dict[str, Any]

    def to_dict(self) -> dict[str, Any]:
        return {
            "items": self.items,
            "annotators": list(self.annotators),
            "instruction_class": self.instruction_class,
            "ambiguity": self.ambiguity,
            "spans": self.spans,
            "boxes": self.boxes,
        }


def agreement(store: AnnotationStore) -> Agreement:
    """The agreement of a review folder's annotators (see the module docstring)."""
    if store.kind != "review":
        raise AnnotationError(
            f"{store.root} holds {store.kind} annotations; agreement is computed on reviews"
        )
    shared = {k: by for k, by in store.latest().items() if len(by) >= 2}
    if not shared:
        raise AnnotationError(f"{store.root}: no item was labelled by two or more annotators")
    labels = {
        k: {a: r.label for a, r in by.items() if isinstance(r.label, ReviewLabel)} for k, by in shared.items()
    }

    def ratings(field: str) -> dict[str, dict[str, str]]:
        out: dict[str, dict[str, str]] = {}
        for k, by in labels.items():
            got = {a: getattr(lab, field) for a, lab in by.items() if getattr(lab, field) is not None}
            if len(got) >= 2:
                out[k] = got
        return out

    pooled = [span_f1(list(by.values())) for by in labels.values()]
    matched, total = sum(p["matched"] for p in pooled), sum(p["total"] for p in pooled)
    ious = [v for by in labels.values() for v in box_ious(list(by.values()))]
    return Agreement(
        items=len(shared),
        annotators=tuple(sorted({a for by in shared.values() for a in by})),
        instruction_class=kappa(ratings("instruction_class")),
        ambiguity=kappa(ratings("ambiguity")),
        spans={"f1": (matched / total) if total else None, "pairs_spans": total},
        boxes={
            "pairs": len(ious),
            "mean_iou": sum(ious) / len(ious) if ious else None,
            "share_iou_above_0.5": sum(v > IOU_THRESHOLD for v in ious) / len(ious) if ious else None,
        },
    )


def agreement_lines(result: Agreement) -> list[str]:
    def num(value: float | None, fmt: str = "{:.3f}") -> str:
        return "n/a" if value is None else fmt.format(value)

    lines = [
        f"{result.items} items labelled by 2+ of {len(result.annotators)} annotators "
        f"({', '.join(result.annotators)})"
    ]
    for name in ("instruction_class", "ambiguity"):
        k = getattr(result, name)
        lines.append(f"  {name:<18} {k['method'] or '-'} kappa {num(k['kappa'])} over {k['items']} items")
    lines.append(f"  {'spans':<18} F1 {num(result.spans['f1'])} (exact start, end and type)")
    b = result.boxes
    lines.append(
        f"  {'boxes':<18} mean IoU {num(b['mean_iou'])}, "
        f"IoU > 0.5 in {num(b['share_iou_above_0.5'], '{:.1%}')} "
        f"of {b['pairs']} pairs"
    )
    return lines
