"""Pixel boxes: the one plain intersection-over-union of two `xyxy` boxes.

Every IoU the toolkit reports or decides on (BR's > 0.5, a proposal's
match, a skill's choice of label) is this one; the batched torch version
used in training is `toolkit.model.boxes`.
"""

from __future__ import annotations

from collections.abc import Sequence


def iou_xyxy(a: Sequence[float], b: Sequence[float]) -> float:
    """Plain intersection over union of two pixel xyxy boxes (0 when the union is empty)."""
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0
