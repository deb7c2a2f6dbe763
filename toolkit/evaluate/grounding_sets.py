"""I-MDETR scored over whole datasets: one record per instruction, rates per group, pooled over sets.

Every benchmark and test that reports ICR / PR / BR of the model on a
dataset (a generated eval set, a committed instruction set, several seeds
pooled) goes through `score_dataset` and `rate_table`, so the figures are
comparable: the same RGB-D proposals (toolkit.perception.proposals, never
the simulator's boxes), the same prediction call, the same definitions
(toolkit/evaluate/grounding.py) and the same intervals (Rate's Wilson).
Pooling concatenates the records of several sets: k and n add up.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from toolkit.evaluate.grounding import GroundingScore, score_prediction, target_roles
from toolkit.evaluate.statistics import Rate

if TYPE_CHECKING:
    from toolkit.dataset.reader import Dataset
    from toolkit.model.predict import IMDETR
    from toolkit.model.records import Prediction

# Groups of `rate_table`: every instruction, then by ambiguity ("ambiguous" = either kind).
AMBIGUITY_GROUPS = ("all", "unambiguous", "ambiguous", "multiple_candidates", "incorrect_reference")
METRICS = ("ICR", "PR", "BR")


@dataclass(frozen=True)
class ScoredInstruction:
    """One instruction's outcome: `targets` maps each role BR checks to its object's instance
    index; `families` come from the instruction's meta (committed sets), `meta` is all of it."""

    set_name: str
    instruction_id: str
    scene_id: str
    view: str
    condition: str
    text: str
    instruction_class: str
    ambiguity: str
    families: tuple[str, ...]
    score: GroundingScore
    phrases_ok_free: bool | None
    latency_ms: float
    prediction: Prediction
    wanted: tuple[tuple[int, int, str, int | None], ...]
    targets: dict[str, int | None] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict, compare=False)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready summary (the predicted phrases with their text and box, not the raw queries)."""
        return {
            "set": self.set_name,
            "instruction_id": self.instruction_id,
            "scene_id": self.scene_id,
            "view": self.view,
            "condition": self.condition,
            "text": self.text,
            "instruction_class": self.instruction_class,
            "ambiguity": self.ambiguity,
            "families": list(self.families),
            "class_ok": self.score.class_ok,
            "phrases_ok": self.score.phrases_ok,
            "boxes_ok": self.score.boxes_ok,
            "predicted_class": self.prediction.instruction_class,
            "predicted_phrases": [
                {
                    "text": p.text,
                    "start": p.start,
                    "end": p.end,
                    "entity_type": p.entity_type,
                    "box_xyxy": None if p.box_xyxy is None else [round(float(v), 1) for v in p.box_xyxy],
                }
                for p in self.prediction.phrases
            ],
            "wanted_phrases": [
                {"text": self.text[s:e], "start": s, "end": e, "entity_type": t, "object_index": i}
                for s, e, t, i in self.wanted
            ],
        }


def score_dataset(
    model: IMDETR,
    dataset: Dataset,
    *,
    set_name: str,
    condition: str | None,
    free: IMDETR | None = None,
    on_instruction: Callable[[], None] | None = None,
) -> list[ScoredInstruction]:
    """Predict and score every instruction of `dataset` (of one condition; None = all).

    `free`, when given, is the same network decoding phrases without the
    class grammar: its PR is kept beside (`phrases_ok_free`), from a call
    made after the timed one so the latency is that of `model` alone.
    """
    from toolkit.perception.proposals import propose_boxes

    out = []
    for instruction in dataset.iter_instructions(condition=condition):
        frame = dataset.view_frame(instruction.scene_id, instruction.view)
        proposals = propose_boxes(frame.rgb, frame.depth_m, frame.intrinsics)
        start = time.perf_counter()
        prediction = model.predict(frame.rgb, frame.depth_m, instruction.text, proposals)
        latency_ms = 1000 * (time.perf_counter() - start)
        free_ok = None
        if free is not None:
            free_prediction = free.predict(frame.rgb, frame.depth_m, instruction.text, proposals)
            free_ok = score_prediction(free_prediction, instruction, frame).phrases_ok
        meta = instruction.meta
        out.append(
            ScoredInstruction(
                set_name=set_name,
                instruction_id=str(meta.get("instruction_id", "")),
                scene_id=instruction.scene_id,
                view=instruction.view,
                condition=str(meta.get("condition", "")),
                text=instruction.text,
                instruction_class=instruction.instruction_class,
                ambiguity=instruction.ambiguity,
                families=tuple(str(f) for f in meta.get("families", ())),
                score=score_prediction(prediction, instruction, frame),
                phrases_ok_free=free_ok,
                latency_ms=latency_ms,
                prediction=prediction,
                wanted=tuple((s.start, s.end, s.entity_type, s.object_index) for s in instruction.spans),
                targets=target_roles(instruction),
                meta=dict(meta),
            )
        )
        if on_instruction is not None:
            on_instruction()
    return out


def rates(records: Iterable[ScoredInstruction]) -> dict[str, Rate]:
    """ICR and PR over the records; BR over those with a target (not-supported ones have none)."""
    items = list(records)
    return {
        "ICR": Rate.of(r.score.class_ok for r in items),
        "PR": Rate.of(r.score.phrases_ok for r in items),
        "BR": Rate.of(r.score.boxes_ok for r in items if r.score.boxes_ok is not None),
    }


def in_group(record: ScoredInstruction, group: str) -> bool:
    if group == "all":
        return True
    if group == "ambiguous":
        return record.ambiguity != "unambiguous"
    return record.ambiguity == group


def rate_table(records: Sequence[ScoredInstruction]) -> dict[str, dict[str, Rate]]:
    """Rates per ambiguity group (groups with no instruction are left out)."""
    return {
        group: rates(members)
        for group in AMBIGUITY_GROUPS
        if (members := [r for r in records if in_group(r, group)])
    }


def rates_by(
    records: Sequence[ScoredInstruction], key: Callable[[ScoredInstruction], Iterable[str]]
) -> dict[str, dict[str, Rate]]:
    """Rates per value of `key` (a record may count in several, e.g. its phrasing families)."""
    groups: dict[str, list[ScoredInstruction]] = {}
    for record in records:
        for value in key(record):
            groups.setdefault(value, []).append(record)
    return {value: rates(members) for value, members in sorted(groups.items())}


def table_to_dict(table: dict[str, dict[str, Rate]]) -> dict[str, dict[str, Any]]:
    return {group: {m: r.to_dict() for m, r in row.items()} for group, row in table.items()}
