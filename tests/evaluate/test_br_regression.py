"""Regression guard: the shipped I-MDETR's pooled BR on a small fixed eval set stays above a floor.

The guard set (tests/data/guard_set) holds the generated without-naming
instructions of two scenes from each of the eval sets of seeds 1, 2 and 3,
rendered again from their committed specs; it is scored by the benchmarks'
own function (toolkit/evaluate/grounding_sets.py), so a change that lowers
BR there fails here, in the default suite.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from toolkit.dataset.instruction_sets import materialize
from toolkit.dataset.reader import open_dataset
from toolkit.evaluate.grounding_sets import rate_table, score_dataset

GUARD = Path(__file__).resolve().parents[1] / "data" / "guard_set"
# Measured with the shipped checkpoint and the default decoding: 58 of the 68 unambiguous
# instructions with a target (85.3%, with and without the spatial-relation step, which chooses
# the box in 9 instructions there; `python -m bench.bench_imdetr_eval --data tests/data/guard_set`,
# bench/results/imdetr_eval_without_naming_guard_set.json). The figure is
# deterministic (fp32, proposals from the same rendered pixels), so only a change to the model,
# the proposals, the rendering or the scoring moves it; the floor sits two groundings under it
# (56/68 = 82.4% passes, 55/68 fails) to leave room for float differences between CPUs.
BR_MEASURED = (58, 68)
BR_FLOOR = 0.82


@pytest.fixture(scope="module")
def guard_records(tmp_path_factory: pytest.TempPathFactory) -> list:
    from toolkit.model.checkpoint import DEFAULT_CHECKPOINT_DIR, load_checkpoint

    dataset = open_dataset(materialize(GUARD, tmp_path_factory.mktemp("guard")))
    model = load_checkpoint(DEFAULT_CHECKPOINT_DIR)
    return score_dataset(model, dataset, set_name="guard", condition="without_naming")


def test_the_shipped_checkpoint_keeps_its_pooled_br_on_the_guard_set(guard_records: list) -> None:
    br = rate_table(guard_records)["unambiguous"]["BR"]
    assert br.n == BR_MEASURED[1]
    assert br.value >= BR_FLOOR, f"BR on the guard set fell to {br} (floor {100 * BR_FLOOR:.1f}%)"


def test_every_seed_of_the_guard_set_is_scored(guard_records: list) -> None:
    seeds = {r.scene_id.split("-")[0] for r in guard_records}
    assert seeds == {"s1", "s2", "s3"}


def test_boxes_the_relation_step_chose_are_query_boxes_with_their_proposal(guard_records: list) -> None:
    chosen = [
        (r.prediction, p) for r in guard_records for p in r.prediction.phrases if p.relation
    ]
    # The guard set's generated instructions narrow some references by a relation.
    assert chosen, "the spatial-relation step chose no box on the guard set"
    for prediction, phrase in chosen:
        assert phrase.proposal_index is not None
        assert any(np.allclose(phrase.box_xyxy, box) for box in prediction.boxes_xyxy)
