"""The validation metrics printed during training: the evaluator's ICR, PR and BR.

Each validation output is decoded exactly as `IMDETR.predict` decodes it
(`decode_prediction`, phrase grammar on) and scored by
`toolkit.evaluate.grounding.score_against`, the definition the evaluator and
the benchmarks use: BR judges the top-scoring predicted phrase of each role,
not the query of the annotated span's tokens.

One difference is left, because the training labels do not hold it: a role
whose annotated span is a name carries no box label (`TargetPhrase.box_xyxy`
is None for names), so training's BR checks the typed roles (src, dst,
object_to_be_named) only; a typed role whose object is out of view fails, as
in the evaluator.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from toolkit.evaluate.grounding import GroundingScore, score_against
from toolkit.model.decode import decode_prediction
from toolkit.model.records import BOXED_ENTITY_TYPES, SampleLabels
from toolkit.model.text_encoder import CharSpan


def score_instruction(
    outputs: dict[str, torch.Tensor],
    i: int,
    labels: SampleLabels,
    char_spans: tuple[CharSpan, ...],
    temperature: float,
    *,
    truncated: bool = False,
) -> GroundingScore:
    """Score image ``i`` of a batch of `IMDETRModel.forward` outputs against its sample's labels."""
    prediction = decode_prediction(
        outputs,
        i,
        text=labels.text,
        char_spans=char_spans,
        image_wh=labels.image_wh,
        temperature=temperature,
        truncated=truncated,
    )
    role_boxes = {p.entity_type: p.box_xyxy for p in labels.phrases if p.entity_type in BOXED_ENTITY_TYPES}
    return score_against(
        prediction,
        instruction_class=labels.instruction_class,
        phrases={(p.start, p.end, p.entity_type) for p in labels.phrases},
        role_boxes=role_boxes,
    )


def summarise(results: Sequence[GroundingScore]) -> dict[str, float]:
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
