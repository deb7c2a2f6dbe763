"""Scoring one I-MDETR prediction against its instruction, as the paper defines ICR, PR, BR.

- ICR: the predicted instruction class is the annotated one.
- PR: the set of extracted phrases, as (start, end, entity type), equals the
  annotated set exactly (an extra or a missing phrase is a failure).
- BR: for every target role of the instruction (src and dst for
  pick-and-place, object_to_be_named for naming), the model's top-scoring
  phrase of that role has a box whose plain IoU with the ground-truth box of
  the intended object, in pixels, is > 0.5. A role whose object is not seen
  in the view, or a missing phrase, fails. Not-supported instructions have
  no target and are left out of BR (`boxes_ok` is None).

A `name` span stands for its role's object in pick-and-place (as the paper's
system does: "src or name"), so for BR a name phrase may serve a role whose
annotated span is a name.

`score_against` is the one definition: the evaluator, the trials, the
benchmarks and the BR printed during training (`toolkit.model.metrics`) all
score through it.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from dataclasses import dataclass

from toolkit.boxes import iou_xyxy
from toolkit.language.records import Instruction
from toolkit.model.records import Prediction, TypedPhrase
from toolkit.sim.render import ViewFrame, ViewTruth

IOU_THRESHOLD = 0.5
Box = tuple[float, float, float, float]


@dataclass(frozen=True)
class GroundingScore:
    class_ok: bool
    phrases_ok: bool
    boxes_ok: bool | None


def target_roles(instruction: Instruction) -> dict[str, int | None]:
    """Role -> intended object index, for the roles BR checks."""
    if instruction.instruction_class == "pick-and-place":
        return {"src": instruction.src_index, "dst": instruction.dst_index}
    if instruction.instruction_class == "naming-object":
        return {"object_to_be_named": instruction.named_index}
    return {}


def _role_of_span(instruction: Instruction, entity_type: str, object_index: int | None) -> str:
    if entity_type != "name" or object_index is None:
        return entity_type
    if object_index == instruction.src_index:
        return "src"
    if object_index == instruction.dst_index:
        return "dst"
    return entity_type


def best_phrase(prediction: Prediction, role: str, *, name_may_serve: bool) -> TypedPhrase | None:
    """The top-scoring predicted phrase for a role (a name phrase too, when allowed)."""
    wanted = {role, "name"} if name_may_serve else {role}
    found = [p for p in prediction.phrases if p.entity_type in wanted]
    return max(found, key=lambda p: p.score, default=None)


def score_prediction(
    prediction: Prediction, instruction: Instruction, frame: ViewTruth | ViewFrame
) -> GroundingScore:
    """ICR/PR/BR outcomes of one prediction against the view's truth (see the module docstring)."""
    named_roles = {
        _role_of_span(instruction, s.entity_type, s.object_index)
        for s in instruction.spans
        if s.entity_type == "name"
    }
    targets = {}
    for role, index in target_roles(instruction).items():
        seen = frame.box_of(index) if index is not None else None
        targets[role] = seen.box_xyxy if seen is not None else None
    return score_against(
        prediction,
        instruction_class=instruction.instruction_class,
        phrases={(s.start, s.end, s.entity_type) for s in instruction.spans},
        role_boxes=targets,
        named_roles=named_roles,
    )


def score_against(
    prediction: Prediction,
    *,
    instruction_class: str,
    phrases: set[tuple[int, int, str]],
    role_boxes: Mapping[str, Box | None],
    named_roles: Collection[str] = (),
) -> GroundingScore:
    """ICR/PR/BR of a prediction against the annotated class, phrases (start, end, entity type)
    and the true box of each role BR checks (None: its object is not in view, which fails).

    named_roles: the roles whose annotated span is a name, which a name phrase may serve.
    No role boxes: BR does not apply (`boxes_ok` None).
    """
    boxes_ok: bool | None = None
    if role_boxes:
        hits = []
        for role, true_box in role_boxes.items():
            phrase = best_phrase(prediction, role, name_may_serve=role in named_roles)
            hits.append(
                true_box is not None
                and phrase is not None
                and phrase.box_xyxy is not None
                and iou_xyxy(phrase.box_xyxy, true_box) > IOU_THRESHOLD
            )
        boxes_ok = all(hits)
    return GroundingScore(
        class_ok=prediction.instruction_class == instruction_class,
        phrases_ok={(p.start, p.end, p.entity_type) for p in prediction.phrases} == phrases,
        boxes_ok=boxes_ok,
    )
