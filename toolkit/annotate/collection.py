"""Instructions collected in Label Studio -> rows for `nametk data import`.

Each annotator's latest instruction for a scene becomes one row: the written text, the view its
boxes are in, and the objects its src and dst boxes mark, found among the dataset's own boxes of
that view (the best IoU above 0.5, the paper's BR rule). A row whose box marks no object of the
scene, or that lacks a src or dst box, is skipped and reported: `nametk run` needs both to judge
a pick-and-place. Rows get the condition `without_naming` and no spans (people write no names
there); a review round on the imported dataset adds class, phrases and ambiguity.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from toolkit.annotate.schema import COLLECTED_ROLES, CollectedLabel
from toolkit.annotate.store import AnnotationStore, annotator_file
from toolkit.boxes import iou_xyxy
from toolkit.evaluate.grounding import IOU_THRESHOLD

CONDITION = "without_naming"


def matched_object(box_xyxy: tuple[float, float, float, float], boxes: dict[int, Any]) -> int | None:
    """The object whose box has the best IoU > 0.5 with `box_xyxy`, else None."""
    scored = sorted(((iou_xyxy(box_xyxy, b), i) for i, b in boxes.items()), reverse=True)
    return scored[0][1] if scored and scored[0][0] > IOU_THRESHOLD else None


def collected_rows(store: AnnotationStore, dataset_dir: Path) -> tuple[list[dict[str, Any]], list[str]]:
    """The import rows, and a line for each skipped instruction."""
    from toolkit.dataset.reader import open_dataset
    from toolkit.dataset.scene_files import boxes_from_meta, read_view_meta

    dataset = open_dataset(dataset_dir)
    rows, skipped = [], []
    for key, by_annotator in sorted(store.latest().items()):
        scene_id = key.split("#", 1)[0]
        for annotator, rev in sorted(by_annotator.items()):
            label = rev.label
            assert isinstance(label, CollectedLabel)
            scene_dir = str(dataset.scene_row(scene_id)["dir"])
            seen = {
                b.index: b.box_xyxy
                for b in boxes_from_meta(read_view_meta(dataset.root, scene_dir, label.view))
            }
            indices: dict[str, int | None] = {}
            for role in COLLECTED_ROLES:
                target = label.target(role)
                indices[role] = None if target is None else matched_object(target.box_xyxy, seen)
            missing = [r for r, i in indices.items() if i is None]
            if missing:
                skipped.append(f"{key} by {annotator}: no object under the {' and '.join(missing)} box")
                continue
            rows.append(
                {
                    "scene_id": scene_id,
                    "text": label.text,
                    "instruction_class": "pick-and-place",
                    "src_index": indices["src"],
                    "dst_index": indices["dst"],
                    "view": label.view,
                    "condition": CONDITION,
                    "instruction_id": f"h-{key.replace('#', '-')}-{annotator_file(annotator)[:-6]}",
                }
            )
    return rows, skipped
