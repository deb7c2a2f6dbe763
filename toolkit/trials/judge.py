"""The judge: the only part of a trial that reads the simulator's truth.

It turns what the system chose into verdicts: which true object a chosen
proposal covers, whether a stored naming view shows the intended object
(IoU > 0.5 with its visible box, the paper's BR rule), and the reason a
trial failed, in pipeline order. Its inputs are `ViewTruth`s and the
instruction's annotation; the system never calls it.
"""

from __future__ import annotations

import numpy as np

from toolkit.boxes import iou_xyxy
from toolkit.evaluate.grounding import IOU_THRESHOLD
from toolkit.sim.render import ViewTruth
from toolkit.sim.world import ROBOT_LABEL

# A proposal covers an object when that object's true pixels are at least this share of its mask.
MIN_COVER = 0.5


def covered_object(truth: ViewTruth, mask: np.ndarray) -> int | None:
    """The object index whose pixels make up most (>= MIN_COVER) of a proposal mask, else None."""
    labels = truth.instance_mask[mask]
    labels = labels[(labels != 0) & (labels != ROBOT_LABEL)]
    if labels.size == 0:
        return None
    values, counts = np.unique(labels, return_counts=True)
    best = int(np.argmax(counts))
    if counts[best] < MIN_COVER * int(mask.sum()):
        return None
    return int(values[best]) - 1


def shows_object(truth: ViewTruth, box_xyxy: tuple[float, float, float, float], index: int) -> bool:
    """The box has IoU > 0.5 with the object's visible box in this view (False if it is not seen)."""
    seen = truth.box_of(index)
    return seen is not None and iou_xyxy(box_xyxy, seen.box_xyxy) > IOU_THRESHOLD


def first_failure(checks: list[tuple[str, bool | None]]) -> str:
    """The name of the first check that failed (None counts as not applicable), "" if none did."""
    return next((name for name, ok in checks if ok is False), "")
