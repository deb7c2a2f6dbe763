"""Ambiguity labels: computed from the scene and the catalog, never assigned."""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.errors import LanguageError
from toolkit.language.ambiguity import ambiguous_reference, combine_labels, label_reference, relabel
from toolkit.language.generator import GeneratorConfig, InstructionGenerator
from toolkit.language.names import NameBank
from toolkit.sim.catalog import Catalog, Expression


def _expression(catalog: Catalog, object_id: str, text: str) -> Expression:
    return next(e for e in catalog[object_id].expressions if e.text == text)


def test_two_bottles_and_the_bottle_is_multiple_candidates(make_scene, catalog: Catalog) -> None:
    context = make_scene(
        ("water_bottle", (0.0, 0.1, 0.0)),
        ("ketchup_bottle", (0.0, -0.1, 0.0)),
        ("white_bowl", (-0.1, 0.0, 0.0)),
    )
    label, fits = label_reference(
        _expression(catalog, "water_bottle", "the bottle"), 0, context, catalog=catalog
    )
    assert (label, fits) == ("multiple_candidates", (0, 1))
    label, fits = label_reference(_expression(catalog, "water_bottle", "the water bottle"), 0, context)
    assert (label, fits) == ("unambiguous", (0,))


def test_the_shiba_dog_for_the_cat_is_incorrect_reference(make_scene, catalog: Catalog) -> None:
    context = make_scene(("cat_figure", (0.0, 0.0, 0.0)), ("white_bowl", (-0.1, 0.0, 0.0)))
    shiba = _expression(catalog, "shiba_dog", "the shiba dog")
    assert label_reference(shiba, 0, context, catalog=catalog) == ("incorrect_reference", ())
    # With the dog on the table too, the phrase fits the dog: still wrong for the cat.
    with_dog = make_scene(("cat_figure", (0.0, 0.0, 0.0)), ("shiba_dog", (0.1, 0.1, 0.0)))
    assert label_reference(shiba, 0, with_dog, catalog=catalog) == ("incorrect_reference", (1,))


def test_combined_label_is_the_most_severe() -> None:
    assert combine_labels([]) == "unambiguous"
    assert combine_labels(["unambiguous", "multiple_candidates"]) == "multiple_candidates"
    assert combine_labels(["multiple_candidates", "incorrect_reference"]) == "incorrect_reference"
    with pytest.raises(LanguageError, match="unknown ambiguity label"):
        combine_labels(["vague"])


@pytest.mark.parametrize("kind", ["multiple_candidates", "incorrect_reference"])
def test_made_on_purpose_references_have_the_computed_label(mixed_scene, catalog: Catalog, kind: str) -> None:
    rng = np.random.default_rng(0)
    for target in (0, 1, 2, 4):
        ref = ambiguous_reference(kind, target, mixed_scene, catalog, rng)
        assert ref is not None
        assert label_reference(ref, target, mixed_scene, catalog=catalog)[0] == kind


def test_incorrect_reference_comes_from_a_similar_object(make_scene, catalog: Catalog) -> None:
    context = make_scene(("cat_figure", (0.0, 0.0, 0.0)), ("white_bowl", (-0.1, 0.0, 0.0)))
    rng = np.random.default_rng(3)
    for _ in range(10):
        ref = ambiguous_reference("incorrect_reference", 0, context, catalog, rng)
        assert ref is not None
        # The cat has no same-category sibling; the phrase comes from an animal toy figure.
        owners = [o for o in catalog if o.id != "cat_figure" and o.satisfies(ref.base)]
        assert any({"toy", "animal"} <= set(o.hypernyms) for o in owners)


def test_generated_labels_survive_recomputation(mixed_scene, make_scene, catalog: Catalog) -> None:
    config = GeneratorConfig(ambiguous_rate=0.5, naming_rate=0.2, negative_rate=0.1, name_rate=0.3)
    generator = InstructionGenerator(catalog, config, names=NameBank(0))
    scenes = [
        mixed_scene,
        make_scene(
            ("cola_can", (0.0, -0.15, 0.0)),
            ("cola_can", (0.0, 0.15, 0.0)),
            ("white_mug", (0.0, 0.0, 0.0)),
            ("basket", (-0.15, 0.0, 0.0)),
        ),
    ]
    labels = []
    for k, context in enumerate(scenes):
        for instruction in generator.generate(context, np.random.default_rng(k), 120):
            again = relabel(instruction, context, catalog=catalog)
            assert again.ambiguity == instruction.ambiguity, instruction.text
            assert again.spans == instruction.spans, instruction.text
            requested = instruction.meta.get("requested_ambiguity")
            if instruction.meta.get("ambiguous_role") is not None:
                assert instruction.ambiguity == requested, instruction.text
            labels.append(instruction.ambiguity)
    assert {"unambiguous", "multiple_candidates", "incorrect_reference"} <= set(labels)
