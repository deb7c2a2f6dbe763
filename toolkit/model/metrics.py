"""Validation metrics of the paper (section IV-B), per instruction.

ICR: instruction class correct.
PR: the set of extracted (start, end, entity_type) phrases equals the target set
    exactly (so extra phrases count as a failure; no target phrases and none
    extracted is a success).
BR: every target phrase of type src / dst / object_to_be_named that has a box
    is grounded (top-1 query for its ground-truth span) to a box with plain
    IoU > 0.5; instructions without such a phrase are left out of BR.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from toolkit.model.boxes import denormalise_cxcywh, iou_xyxy_np
from toolkit.model.decode import ground_tokens, query_coverage
from toolkit.model.phrase_decoding import decode_phrases
from toolkit.model.records import BOXED_ENTITY_TYPES, INSTRUCTION_CLASSES, SampleLabels
from toolkit.model.spans import token_indices
from toolkit.model.text_encoder import CharSpan

BOX_IOU_THRESHOLD = 0.5


@dataclass(frozen=True)
class InstructionResult:
    class_ok: bool
    phrases_ok: bool
    boxes_ok: bool | None  # None: no boxed target phrase


def score_instruction(
    outputs: dict[str, torch.Tensor],
    i: int,
    labels: SampleLabels,
    char_spans: tuple[CharSpan, ...],
    temperature: float,
) -> InstructionResult:
    """Score image ``i`` of a batch of `IMDETRModel.forward` outputs against its sample's labels."""
    n_tokens = len(char_spans)
    pred_class = INSTRUCTION_CLASSES[int(outputs["class_logits"][i].argmax())]
    tag_probs = outputs["bio_logits"][i, :n_tokens].float().softmax(-1).numpy()
    decoded = decode_phrases(tag_probs, char_spans, labels.text, pred_class)
    extracted = {(s.start, s.end, s.entity_type) for s in decoded}
    wanted = {(p.start, p.end, p.entity_type) for p in labels.phrases}
    boxed = [p for p in labels.phrases if p.entity_type in BOXED_ENTITY_TYPES and p.box_xyxy]
    boxes_ok: bool | None = None
    if boxed:
        width, height = labels.image_wh
        valid = ~outputs["query_pad"][i]
        boxes_px = denormalise_cxcywh(outputs["pred_boxes"][i, valid], width, height)
        coverage = query_coverage(outputs, i, n_tokens, temperature)
        hits = []
        for p in boxed:
            query, _ = ground_tokens(coverage, token_indices(char_spans, p.start, p.end))
            gt = np.asarray([p.box_xyxy], dtype=np.float32)
            hits.append(query >= 0 and iou_xyxy_np(boxes_px[query : query + 1], gt)[0, 0] > 0.5)
        boxes_ok = all(hits)
    return InstructionResult(pred_class == labels.instruction_class, extracted == wanted, boxes_ok)


def summarise(results: Sequence[InstructionResult]) -> dict[str, float]:
    """ICR, PR, BR in [0, 1] plus counts ``n`` and ``n_boxed``."""
    n = max(1, len(results))
    boxed = [r.boxes_ok for r in results if r.boxes_ok is not None]
    return {
        "ICR": sum(r.class_ok for r in results) / n,
        "PR": sum(r.phrases_ok for r in results) / n,
        "BR": (sum(boxed) / len(boxed)) if boxed else 0.0,
        "n": float(len(results)),
        "n_boxed": float(len(boxed)),
    }
