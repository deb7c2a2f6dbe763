"""Training targets of one sample, and the fixed proposal assignment.

Phrases with the same box are one object (their token spans merge into one
positive map, as MDETR links a box to several spans). In ``proposals`` mode
each object is assigned the proposal with the highest IoU (greedy, each
proposal used once, IoU above `MIN_ASSIGN_IOU`); objects no proposal covers
get no query.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from toolkit.model.boxes import cxcywh_to_xyxy, normalise_xyxy
from toolkit.model.records import ENTITY_TYPES, INSTRUCTION_CLASSES, GroundingSample, SampleLabels
from toolkit.model.spans import bio_targets, token_indices
from toolkit.model.text_encoder import CharSpan

MIN_ASSIGN_IOU = 0.1


@dataclass(frozen=True)
class SampleTargets:
    """class_idx; bio (L,) int64 tag per token (-100 = ignore);
    boxes (M, 4) normalised cxcywh; token_maps (M, L) float 0/1 positive tokens;
    types (M,) int64 entity-type index of each object.
    """

    class_idx: int
    bio: torch.Tensor
    boxes: torch.Tensor
    token_maps: torch.Tensor
    types: torch.Tensor


def build_targets(labels: SampleLabels, char_spans: tuple[CharSpan, ...]) -> SampleTargets:
    """Targets for a sample's labels, its text tokenized into ``char_spans``.

    Phrases cut off by truncation (no tokens left) are dropped.
    """
    width, height = labels.image_wh
    triples = [(p.start, p.end, p.entity_type) for p in labels.phrases]
    objects: dict[tuple[float, ...], tuple[list[int], int]] = {}
    for p in labels.phrases:
        if p.box_xyxy is None:
            continue
        idx = token_indices(char_spans, p.start, p.end)
        if not idx:
            continue
        key = tuple(float(v) for v in p.box_xyxy)
        tokens, type_idx = objects.get(key, ([], ENTITY_TYPES.index(p.entity_type)))
        objects[key] = (tokens + idx, type_idx)
    n_tokens = len(char_spans)
    boxes_px = np.array(list(objects), dtype=np.float32).reshape(-1, 4)
    token_maps = torch.zeros(len(objects), n_tokens)
    for row, (tokens, _) in enumerate(objects.values()):
        token_maps[row, tokens] = 1.0
    return SampleTargets(
        class_idx=INSTRUCTION_CLASSES.index(labels.instruction_class),
        bio=torch.tensor(bio_targets(char_spans, triples), dtype=torch.int64),
        boxes=torch.from_numpy(normalise_xyxy(boxes_px, width, height)),
        token_maps=token_maps,
        types=torch.tensor([t for _, t in objects.values()], dtype=torch.int64),
    )


def assign_by_proposal_iou(proposals: torch.Tensor, boxes: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Greedy max-IoU assignment of objects to proposals.

    proposals (N, 4), boxes (M, 4), normalised cxcywh -> (query_idx (K,), object_idx (K,)).
    """
    from toolkit.model.boxes import box_iou

    empty = torch.zeros(0, dtype=torch.int64)
    if len(proposals) == 0 or len(boxes) == 0:
        return empty, empty
    iou, _ = box_iou(cxcywh_to_xyxy(proposals), cxcywh_to_xyxy(boxes))
    queries: list[int] = []
    objects: list[int] = []
    flat = torch.argsort(iou.flatten(), descending=True).tolist()
    for pos in flat:
        q, o = divmod(pos, iou.shape[1])
        if iou[q, o] <= MIN_ASSIGN_IOU:
            break
        if q in queries or o in objects:
            continue
        queries.append(q)
        objects.append(o)
    return torch.tensor(queries, dtype=torch.int64), torch.tensor(objects, dtype=torch.int64)


def validate_sample(sample: GroundingSample) -> None:
    """Raise ModelError for a sample whose labels are out of the fixed vocabularies."""
    from toolkit.errors import ModelError

    if sample.instruction_class not in INSTRUCTION_CLASSES:
        raise ModelError(
            f"unknown instruction class {sample.instruction_class!r}; known: {INSTRUCTION_CLASSES}"
        )
    for p in sample.phrases:
        if p.entity_type not in ENTITY_TYPES:
            raise ModelError(f"unknown entity type {p.entity_type!r}; known: {ENTITY_TYPES}")
        if not 0 <= p.start < p.end <= len(sample.text):
            raise ModelError(f"phrase span [{p.start}, {p.end}) outside text of length {len(sample.text)}")
