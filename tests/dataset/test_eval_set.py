"""The eval set on a small scale (2 scenes x 15): planned composition, both conditions, naming scenes."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest

from toolkit.dataset.eval_set import EvalSetConfig, make_eval_set, plan_slots, plan_stress, wide_destination
from toolkit.dataset.reader import Dataset, open_dataset
from toolkit.errors import ConfigError
from toolkit.executor import SerialExecutor
from toolkit.sim.catalog import default_catalog
from toolkit.sim.support import default_supports


@pytest.fixture(scope="module")
def eval_set(tmp_path_factory: pytest.TempPathFactory) -> Dataset:
    root = tmp_path_factory.mktemp("eval") / "eval"
    with SerialExecutor() as executor:
        make_eval_set(
            root,
            seed=5,
            scenes=2,
            per_scene=15,
            views=1,
            width=160,
            height=120,
            executor=executor,
            progress=False,
        )
    return open_dataset(root)


def test_the_plan_follows_the_papers_shares() -> None:
    slots = [s for scene in plan_slots(EvalSetConfig(seed=0)) for s in scene]
    counts = Counter(slots)
    assert len(slots) == 300
    assert counts["multiple_candidates"] + counts["incorrect_reference"] == 51
    assert counts["multiple_candidates"] == 29 and counts["incorrect_reference"] == 22
    assert counts["not_supported"] == 9
    small = Counter(s for scene in plan_slots(EvalSetConfig(scenes=2, seed=5)) for s in scene)
    assert small == {
        "unambiguous": 24,
        "multiple_candidates": 3,
        "incorrect_reference": 2,
        "not_supported": 1,
    }


def test_without_naming_has_the_planned_composition(eval_set: Dataset) -> None:
    plain = list(eval_set.iter_instructions(condition="without_naming"))
    assert len(plain) == 30
    by_class = Counter(i.instruction_class for i in plain)
    assert by_class == {"pick-and-place": 29, "instruction-not-supported": 1}
    by_ambiguity = Counter(i.ambiguity for i in plain if i.instruction_class == "pick-and-place")
    assert by_ambiguity["multiple_candidates"] + by_ambiguity["incorrect_reference"] >= 4
    requested = Counter(i.meta["requested_ambiguity"] for i in plain)
    assert requested["multiple_candidates"] == 3 and requested["incorrect_reference"] == 2
    cell = eval_set.manifest.counts["by_condition"]["without_naming"]
    assert cell["instructions"] == 30 and cell["by_ambiguity"] == dict(Counter(i.ambiguity for i in plain))
    assert {i.template_id.split("-")[0] for i in plain}  # templates recorded
    scenes = {i.scene_id for i in plain}
    assert scenes == {"e0000", "e0001"}
    for sid in scenes:
        assert 6 <= eval_set.scene_row(sid)["n_objects"] <= 8


def test_with_naming_names_every_target_in_its_own_naming_scene(eval_set: Dataset) -> None:
    plain = {
        i.meta["instruction_id"][-2:] + i.scene_id: i
        for i in eval_set.iter_instructions(condition="without_naming")
    }
    named = list(eval_set.iter_instructions(condition="with_naming"))
    naming = [i for i in named if i.instruction_class == "naming-object"]
    renamed = [i for i in named if i.instruction_class != "naming-object"]
    assert len(renamed) == 30
    given: dict[tuple[str, int], str] = {}
    for ins in naming:
        row = eval_set.scene_row(ins.scene_id)
        assert row["kind"] == "naming" and row["n_objects"] == 1 and ins.named_index == 0
        assert ins.name and ins.name in ins.text
        given[(row["shows_scene_id"], row["shows_index"])] = ins.name
    for ins in renamed:
        original = plain[ins.meta["instruction_id"][-2:] + ins.scene_id]
        if ins.instruction_class == "pick-and-place":
            for index in (ins.src_index, ins.dst_index):
                assert given[(ins.scene_id, index)] in ins.text  # type: ignore[index]
            assert ins.text != original.text and ins.meta["ambiguity_without_naming"] == original.ambiguity
        else:
            assert ins.text == original.text
    targets = {(i.scene_id, k) for i in plain.values() for k in (i.src_index, i.dst_index) if k is not None}
    assert set(given) == targets


def test_the_stress_share_is_planned_exactly() -> None:
    config = EvalSetConfig(seed=0)
    slots = plan_slots(config)
    stress = plan_stress(config, slots)
    flat = [
        (label, flag)
        for scene, flags in zip(slots, stress, strict=True)
        for label, flag in zip(scene, flags, strict=True)
    ]
    assert sum(flag for _, flag in flat) == round(0.05 * 291) == 15
    assert not any(flag for label, flag in flat if label == "not_supported")
    assert plan_slots(EvalSetConfig(seed=0, stress_share=0.5)) == slots  # its own seed stream


def test_destinations_fit_their_sources_outside_the_stress_share(eval_set: Dataset) -> None:
    supports = default_supports()
    plain = [i for i in eval_set.iter_instructions(condition="without_naming") if i.src_index is not None]
    awkward = [i for i in plain if i.placement == "awkward"]
    assert len(awkward) == round(0.05 * 29)
    for ins in plain:
        ids = eval_set.scene_row(ins.scene_id)["catalog_ids"]
        assert ins.dst_index is not None
        fits = supports.placement(ids[ins.src_index], ids[ins.dst_index])
        assert ins.placement == (fits or "awkward")
    renamed = {
        i.meta["instruction_id"].replace("-w", "-p"): i.placement
        for i in eval_set.iter_instructions(condition="with_naming")
        if i.instruction_class == "pick-and-place"
    }
    assert renamed == {i.meta["instruction_id"]: i.placement for i in plain}
    by_placement = eval_set.manifest.counts["by_condition"]["without_naming"]["by_placement"]
    assert by_placement.get("awkward") == len(awkward) and sum(by_placement.values()) == len(plain)


def test_every_table_scene_holds_a_wide_destination(eval_set: Dataset) -> None:
    catalog = default_catalog()
    for order, scene_id in enumerate(("e0000", "e0001")):
        wide = wide_destination(catalog, 5, order)
        assert wide in eval_set.scene_row(scene_id)["catalog_ids"]
        assert not catalog[wide].graspable


def test_eval_set_options_are_checked(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="ambiguous_share"):
        make_eval_set(tmp_path / "x", seed=0, ambiguous_share=1.5)
    with pytest.raises(ConfigError, match="unexpected keyword"):
        make_eval_set(tmp_path / "x", seed=0, colour="red")
    assert not (tmp_path / "x").exists()
