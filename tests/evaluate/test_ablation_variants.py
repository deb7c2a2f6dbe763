"""The ablation variants that switch a decoding step of I-MDETR reach the predictor."""

from __future__ import annotations

from toolkit.evaluate.ablation import variants
from toolkit.evaluate.replay import ReplayConfig
from toolkit.model.checkpoint import DEFAULT_CHECKPOINT_DIR
from toolkit.trials.run import BASELINE_MATCHER, _models


def test_the_relations_ablation_scores_both_conditions_with_the_step_on_then_off() -> None:
    base = ReplayConfig(imdetr_dir=str(DEFAULT_CHECKPOINT_DIR), matcher_dir="unused")
    on, off = variants("relations", base)
    assert (on.config.spatial_relations, off.config.spatial_relations) == (True, False)
    assert on.conditions == off.conditions == ("without_naming", "with_naming")


def test_each_setting_of_the_step_gets_its_own_predictor() -> None:
    imdetr = str(DEFAULT_CHECKPOINT_DIR)
    with_step, _ = _models(imdetr, BASELINE_MATCHER, True, True)
    without, _ = _models(imdetr, BASELINE_MATCHER, True, False)
    assert with_step.spatial_relations and not without.spatial_relations
    assert with_step is not without
