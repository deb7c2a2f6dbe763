"""Output schema and awkward input of `IMDETR.predict`."""

from __future__ import annotations

import json
from collections.abc import Callable

import numpy as np
import pytest
import torch

from toolkit.errors import ModelError
from toolkit.model.predict import IMDETR
from toolkit.model.records import ENTITY_TYPES, INSTRUCTION_CLASSES, GroundingSample, Prediction

Factory = Callable[[int, int], list[GroundingSample]]


@pytest.fixture(scope="module")
def sample(sample_factory: Factory) -> GroundingSample:
    return sample_factory(1, 5)[0]


def _check_schema(pred: Prediction, text: str, width: int, height: int) -> None:
    assert pred.instruction_class in INSTRUCTION_CLASSES
    assert set(pred.class_probs) == set(INSTRUCTION_CLASSES)
    assert sum(pred.class_probs.values()) == pytest.approx(1.0, abs=1e-5)
    assert pred.boxes_xyxy.dtype == np.float32 and pred.boxes_xyxy.shape[1] == 4
    assert pred.box_scores.shape == (len(pred.boxes_xyxy),)
    assert (pred.boxes_xyxy[:, [0, 2]] <= width).all() and (pred.boxes_xyxy[:, [1, 3]] <= height).all()
    assert (pred.boxes_xyxy[:, :2] <= pred.boxes_xyxy[:, 2:]).all()
    for p in pred.phrases:
        assert p.entity_type in ENTITY_TYPES
        assert 0 <= p.start < p.end <= len(text)
        assert p.text == text[p.start : p.end]
        assert 0.0 <= p.score <= 1.0 and 0.0 <= p.box_score <= 1.0


def test_schema(untrained_predictor: IMDETR, sample: GroundingSample) -> None:
    pred = untrained_predictor.predict(sample.rgb, sample.depth_m, sample.text, sample.proposals_xyxy)
    _check_schema(pred, sample.text, 160, 120)
    assert len(pred.boxes_xyxy) == len(sample.proposals_xyxy)
    assert not pred.truncated


def test_any_image_size(untrained_predictor: IMDETR) -> None:
    rgb = np.zeros((150, 201, 3), dtype=np.uint8)
    depth = np.ones((150, 201), dtype=np.float32)
    boxes = np.array([[10, 10, 60, 70], [100, 20, 200, 149]], dtype=np.float32)
    pred = untrained_predictor.predict(rgb, depth, "pick up the box", boxes)
    _check_schema(pred, "pick up the box", 201, 150)
    assert len(pred.boxes_xyxy) == 2


@pytest.mark.parametrize("text", ["", "   ", "\n\t"])
def test_empty_text_is_not_supported(untrained_predictor: IMDETR, sample: GroundingSample, text: str) -> None:
    pred = untrained_predictor.predict(sample.rgb, sample.depth_m, text, sample.proposals_xyxy)
    assert pred.instruction_class == "instruction-not-supported"
    assert pred.class_probs["instruction-not-supported"] == 1.0
    assert pred.phrases == ()


def test_very_long_text_is_truncated(untrained_predictor: IMDETR, sample: GroundingSample) -> None:
    text = "pick up the red block " * 200
    pred = untrained_predictor.predict(sample.rgb, sample.depth_m, text, sample.proposals_xyxy)
    assert pred.truncated
    _check_schema(pred, text, 160, 120)
    assert all(p.end < 400 for p in pred.phrases)  # 64 tokens reach only the start


@pytest.mark.parametrize("name", ["Maru chan", "Zoë", "太郎", "Zoe\u0301", "🐱 Neko"])
def test_non_ascii_names(untrained_predictor: IMDETR, sample: GroundingSample, name: str) -> None:
    text = f"the red block is called {name}"
    tokens = untrained_predictor.model.text_encoder.tokenize([text])
    spans = [sp for sp in tokens.char_spans[0] if sp is not None]
    start = text.index(name)
    in_name = [sp for sp in spans if sp[1] > start]
    assert in_name[0][0] == start and in_name[-1][1] == len(text)
    assert all(text[s:e].strip() for s, e in in_name)
    pred = untrained_predictor.predict(sample.rgb, sample.depth_m, text, sample.proposals_xyxy)
    _check_schema(pred, text, 160, 120)


def test_nan_depth_is_no_reading(untrained_predictor: IMDETR, sample: GroundingSample) -> None:
    depth = sample.depth_m.copy()
    depth[:20] = np.nan
    depth[20:30] = -1.0
    zeros = sample.depth_m.copy()
    zeros[:30] = 0.0
    a = untrained_predictor.predict(sample.rgb, depth, sample.text, sample.proposals_xyxy)
    b = untrained_predictor.predict(sample.rgb, zeros, sample.text, sample.proposals_xyxy)
    assert np.array_equal(a.boxes_xyxy, b.boxes_xyxy)
    assert a.class_probs == b.class_probs


@pytest.mark.parametrize(
    ("rgb", "match"),
    [
        (np.zeros((120, 160), dtype=np.uint8), r"shape \(H, W, 3\)"),
        (np.zeros((120, 160, 4), dtype=np.uint8), r"shape \(H, W, 3\)"),
        (np.zeros((120, 160, 3), dtype=np.float32), "dtype uint8"),
        (np.zeros((8, 160, 3), dtype=np.uint8), ">= 16 px"),
        ([[1, 2, 3]], "numpy array"),
    ],
)
def test_bad_image_is_a_model_error(untrained_predictor: IMDETR, rgb: object, match: str) -> None:
    with pytest.raises(ModelError, match=match):
        untrained_predictor.predict(rgb, np.zeros((120, 160), np.float32), "pick it", None)  # type: ignore[arg-type]


def test_bad_depth_and_proposals_are_model_errors(
    untrained_predictor: IMDETR, sample: GroundingSample
) -> None:
    with pytest.raises(ModelError, match="depth_m"):
        untrained_predictor.predict(sample.rgb, np.zeros((60, 80), np.float32), sample.text, None)
    with pytest.raises(ModelError, match="NaN"):
        untrained_predictor.predict(sample.rgb, sample.depth_m, sample.text, np.full((1, 4), np.nan))
    with pytest.raises(ModelError, match="proposals_xyxy"):
        untrained_predictor.predict(sample.rgb, sample.depth_m, sample.text, np.zeros((3, 5)))
    with pytest.raises(ModelError, match="proposal_fn"):
        untrained_predictor.predict(sample.rgb, sample.depth_m, sample.text, None)
    with pytest.raises(ModelError, match="text must be a str"):
        untrained_predictor.predict(sample.rgb, sample.depth_m, None, None)  # type: ignore[arg-type]


def test_no_proposals_gives_no_boxes(untrained_predictor: IMDETR, sample: GroundingSample) -> None:
    pred = untrained_predictor.predict(sample.rgb, sample.depth_m, sample.text, np.zeros((0, 4)))
    assert pred.boxes_xyxy.shape == (0, 4)
    assert all(p.box_xyxy is None for p in pred.phrases)


def test_proposal_fn_is_called_and_batch_matches_single(
    untrained_predictor: IMDETR, sample_factory: Factory
) -> None:
    samples = sample_factory(3, 7)
    calls: list[tuple[int, int]] = []

    def propose(rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
        calls.append(rgb.shape[:2])
        return np.array([[5, 5, 40, 40], [60, 30, 120, 90]], dtype=np.float32)

    predictor = IMDETR(untrained_predictor.model, proposal_fn=propose)
    batch = predictor.predict_batch(
        [s.rgb for s in samples], [s.depth_m for s in samples], [s.text for s in samples]
    )
    assert len(calls) == 3 and len(batch) == 3
    single = predictor.predict(samples[1].rgb, samples[1].depth_m, samples[1].text)
    assert batch[1].instruction_class == single.instruction_class
    np.testing.assert_allclose(batch[1].boxes_xyxy, single.boxes_xyxy, atol=1e-3)
    with pytest.raises(ModelError, match="batch lengths differ"):
        predictor.predict_batch([samples[0].rgb], [], ["x"])


def test_side_by_side_stages_give_the_serial_outputs(
    untrained_predictor: IMDETR, sample_factory: Factory
) -> None:
    samples = sample_factory(2, 11)
    args = ([s.rgb for s in samples], [s.depth_m for s in samples], [s.text for s in samples])
    props = [s.proposals_xyxy for s in samples]
    threads_before = torch.get_num_threads()
    side_by_side = IMDETR(untrained_predictor.model, stage_threads=1).predict_batch(*args, props)
    serial = IMDETR(untrained_predictor.model, stage_threads=None).predict_batch(*args, props)
    assert torch.get_num_threads() == threads_before
    for a, b in zip(side_by_side, serial, strict=True):
        assert a.instruction_class == b.instruction_class
        assert [(p.start, p.end, p.entity_type) for p in a.phrases] == [
            (p.start, p.end, p.entity_type) for p in b.phrases
        ]
        np.testing.assert_allclose(a.boxes_xyxy, b.boxes_xyxy, atol=1e-3)
        np.testing.assert_allclose(a.box_scores, b.box_scores, atol=1e-4)
    with pytest.raises(ModelError, match="stage_threads"):
        IMDETR(untrained_predictor.model, stage_threads=0)


def test_a_prediction_survives_json(untrained_predictor: IMDETR, sample: GroundingSample) -> None:
    pred = untrained_predictor.predict(sample.rgb, sample.depth_m, sample.text, sample.proposals_xyxy)
    back = Prediction.from_dict(json.loads(json.dumps(pred.to_dict())))
    assert back.instruction_class == pred.instruction_class and back.class_probs == pred.class_probs
    assert back.phrases == pred.phrases and back.truncated == pred.truncated
    np.testing.assert_array_equal(back.boxes_xyxy, pred.boxes_xyxy)
    np.testing.assert_array_equal(back.box_scores, pred.box_scores)
    assert back.boxes_xyxy.dtype == np.float32


def test_reused_features_give_the_same_predictions_bit_for_bit(
    untrained_predictor: IMDETR, sample_factory: Factory
) -> None:
    from toolkit.model.predict import FeatureMemo

    a, b = sample_factory(2, 13)
    reads = [(s, text) for s in (a, b) for text in (a.text, b.text)]

    def predict_all() -> list[str]:
        return [
            json.dumps(untrained_predictor.predict(s.rgb, s.depth_m, text, s.proposals_xyxy).to_dict())
            for s, text in reads
        ]

    plain = predict_all()
    memo = FeatureMemo(max_images=1)
    with untrained_predictor.reusing_features(memo):
        reused = predict_all()
    assert reused == plain
    # a's image: computed, then reused for the second text; b's replaces it (one kept at most)
    assert (memo.misses, memo.hits, len(memo.images)) == (2, 2, 1)
    assert set(memo.texts) == {a.text, b.text}
    untrained_predictor.predict(a.rgb, a.depth_m, a.text, a.proposals_xyxy)  # outside: not looked up
    assert (memo.misses, memo.hits) == (2, 2)
