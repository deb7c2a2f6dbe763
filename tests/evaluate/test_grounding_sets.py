"""Rates over scored instructions: groups, pooling by concatenation, families."""

from __future__ import annotations

import numpy as np

from toolkit.evaluate.grounding import GroundingScore
from toolkit.evaluate.grounding_sets import ScoredInstruction, rate_table, rates_by, table_to_dict
from toolkit.model.records import Prediction

_PREDICTION = Prediction(
    instruction_class="pick-and-place",
    class_probs={"pick-and-place": 1.0},
    phrases=(),
    boxes_xyxy=np.zeros((0, 4), np.float32),
    box_scores=np.zeros(0, np.float32),
)


def _record(
    set_name: str, ambiguity: str, ok: tuple[bool, bool, bool | None], families=()
) -> ScoredInstruction:  # type: ignore[no-untyped-def]
    return ScoredInstruction(
        set_name=set_name,
        instruction_id="x",
        scene_id="e0000",
        view="front",
        condition="without_naming",
        text="t",
        instruction_class="pick-and-place",
        ambiguity=ambiguity,
        families=tuple(families),
        score=GroundingScore(*ok),
        phrases_ok_free=None,
        latency_ms=1.0,
        prediction=_PREDICTION,
        wanted=(),
    )


def test_pooling_adds_the_counts_of_every_set_and_br_skips_instructions_without_a_target() -> None:
    one = [
        _record("seed 1", "unambiguous", (True, True, True)),
        _record("seed 1", "unambiguous", (True, False, False)),
    ]
    two = [
        _record("seed 2", "unambiguous", (True, True, True)),
        _record("seed 2", "multiple_candidates", (False, True, False)),
        _record("seed 2", "unambiguous", (True, True, None)),  # not supported: no target
    ]
    pooled = rate_table(one + two)
    assert (pooled["all"]["ICR"].k, pooled["all"]["ICR"].n) == (4, 5)
    assert (pooled["unambiguous"]["BR"].k, pooled["unambiguous"]["BR"].n) == (2, 3)
    assert (pooled["ambiguous"]["BR"].k, pooled["ambiguous"]["BR"].n) == (0, 1)
    assert "incorrect_reference" not in pooled
    per_set = [rate_table(one)["unambiguous"]["BR"], rate_table(two)["unambiguous"]["BR"]]
    assert sum(r.k for r in per_set) == pooled["unambiguous"]["BR"].k
    as_json = table_to_dict(pooled)
    assert as_json["unambiguous"]["BR"]["wilson95"][0] < 2 / 3 < as_json["unambiguous"]["BR"]["wilson95"][1]


def test_a_record_counts_in_each_of_its_families() -> None:
    records = [
        _record("s", "unambiguous", (True, True, False), families=("terse", "relational")),
        _record("s", "unambiguous", (False, True, True), families=("terse",)),
    ]
    table = rates_by(records, lambda r: r.families)
    assert list(table) == ["relational", "terse"]
    assert (table["terse"]["ICR"].k, table["terse"]["ICR"].n) == (1, 2)
    assert (table["relational"]["BR"].k, table["relational"]["BR"].n) == (0, 1)
