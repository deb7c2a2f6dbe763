"""The BR printed during training is the evaluator's BR (`toolkit.evaluate.grounding`)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from toolkit.evaluate.grounding import score_against
from toolkit.model.checkpoint import load_checkpoint
from toolkit.model.features import FeatureCache
from toolkit.model.metrics import summarise
from toolkit.model.records import BOXED_ENTITY_TYPES, GroundingSample
from toolkit.model.sample_index import index_samples
from toolkit.model.train import evaluate

Run = tuple[Path, dict[str, Any], list[GroundingSample]]


def test_training_validation_scores_what_the_evaluator_scores_on_predict(
    trained_run: Run, sample_factory: Callable[[int, int], list[GroundingSample]]
) -> None:
    out, _, _ = trained_run
    unseen = sample_factory(12, 7)
    predictor = load_checkpoint(out / "checkpoint")
    cache = FeatureCache(None)
    items = index_samples(unseen, predictor.model, cache)
    during_training = evaluate(predictor.model, items, cache, precision="fp32", batch_size=5)

    scored = []
    for s in unseen:
        prediction = predictor.predict(s.rgb, s.depth_m, s.text, s.proposals_xyxy)
        scored.append(
            score_against(
                prediction,
                instruction_class=s.instruction_class,
                phrases={(p.start, p.end, p.entity_type) for p in s.phrases},
                role_boxes={
                    p.entity_type: p.box_xyxy for p in s.phrases if p.entity_type in BOXED_ENTITY_TYPES
                },
            )
        )
    assert during_training == summarise(scored)
    assert during_training["n_boxed"] > 0
