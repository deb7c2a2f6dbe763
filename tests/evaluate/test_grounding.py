"""ICR / PR / BR outcomes of one prediction, on hand-made predictions and views."""

from __future__ import annotations

import numpy as np

from toolkit.boxes import iou_xyxy
from toolkit.evaluate.grounding import score_prediction
from toolkit.language.records import EntitySpan, Instruction
from toolkit.model.records import Prediction, TypedPhrase
from toolkit.sim.cameras import Intrinsics
from toolkit.sim.render import ObjectBox, ViewFrame, make_frame

TEXT = "put the red can on the tray"
CAN, TRAY = (100.0, 100.0, 140.0, 180.0), (300.0, 200.0, 460.0, 300.0)


def _frame() -> ViewFrame:
    boxes = (ObjectBox(0, "cola_can", CAN, 100, 1.0), ObjectBox(1, "wooden_tray", TRAY, 900, 1.0))
    return make_frame("front", np.zeros((480, 640, 3), np.uint8), np.zeros((480, 640), np.float32),
                      Intrinsics.from_fovy(640, 480, 45.0), np.eye(4), np.zeros((480, 640), np.uint8), boxes)


def _instruction() -> Instruction:
    spans = (EntitySpan(4, 15, "src", 0), EntitySpan(19, 27, "dst", 1))
    return Instruction(TEXT, "pick-and-place", spans, src_index=0, dst_index=1)


def _phrase(
    start: int, end: int, kind: str, box: tuple[float, ...] | None, score: float = 0.9
) -> TypedPhrase:
    return TypedPhrase(TEXT[start:end], start, end, kind, score, box, 0.8)  # type: ignore[arg-type]


def _prediction(cls: str, *phrases: TypedPhrase) -> Prediction:
    return Prediction(cls, {cls: 1.0}, phrases, np.zeros((0, 4), np.float32), np.zeros(0, np.float32))


def test_iou() -> None:
    assert iou_xyxy(CAN, CAN) == 1.0
    assert iou_xyxy(CAN, TRAY) == 0.0
    assert iou_xyxy((0, 0, 10, 10), (5, 0, 15, 10)) == 50 / 150


def test_a_perfect_prediction_scores_on_every_metric() -> None:
    pred = _prediction("pick-and-place", _phrase(4, 15, "src", CAN), _phrase(19, 27, "dst", TRAY))
    score = score_prediction(pred, _instruction(), _frame())
    assert (score.class_ok, score.phrases_ok, score.boxes_ok) == (True, True, True)


def test_a_box_on_the_wrong_object_fails_br_only() -> None:
    pred = _prediction("pick-and-place", _phrase(4, 15, "src", TRAY), _phrase(19, 27, "dst", TRAY))
    score = score_prediction(pred, _instruction(), _frame())
    assert score.class_ok and score.phrases_ok and score.boxes_ok is False


def test_a_shifted_span_fails_pr_and_a_missing_role_fails_br() -> None:
    pred = _prediction("pick-and-place", _phrase(8, 15, "src", CAN))
    score = score_prediction(pred, _instruction(), _frame())
    assert score.class_ok and not score.phrases_ok and score.boxes_ok is False


def test_the_top_scoring_phrase_of_a_role_is_the_one_judged() -> None:
    pred = _prediction(
        "pick-and-place",
        _phrase(4, 15, "src", TRAY, score=0.95),
        _phrase(4, 15, "src", CAN, score=0.5),
        _phrase(19, 27, "dst", TRAY),
    )
    assert score_prediction(pred, _instruction(), _frame()).boxes_ok is False


def test_not_supported_instructions_have_no_br() -> None:
    instruction = Instruction("there are two cans", "instruction-not-supported", ())
    score = score_prediction(_prediction("pick-and-place"), instruction, _frame())
    assert score.boxes_ok is None and not score.class_ok and score.phrases_ok
