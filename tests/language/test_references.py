"""Referring expressions on hand-built scenes: least detailed unique, and spatial relations."""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.errors import LanguageError
from toolkit.language.references import (
    Reference,
    candidates,
    choose_reference,
    least_detailed_unique,
    usable_expressions,
)
from toolkit.sim.catalog import Catalog, Expression


def test_one_object_needs_no_description(make_scene, catalog: Catalog) -> None:
    context = make_scene(("cat_figure", (0.0, 0.0, 0.0)))
    texts = {e.text for e in least_detailed_unique(0, context, catalog)}
    assert texts == {"it", "the object"}
    ref = choose_reference(0, context, catalog, np.random.default_rng(0))
    assert ref.detail == 0


def test_two_bottles_need_more_than_the_category(make_scene, catalog: Catalog) -> None:
    context = make_scene(
        ("water_bottle", (0.0, 0.1, 0.0)),
        ("ketchup_bottle", (0.0, -0.1, 0.0)),
        ("cat_figure", (0.1, 0.0, 0.0)),
    )
    water = {e.text for e in least_detailed_unique(0, context, catalog)}
    assert "the bottle" not in water
    assert {"the water bottle", "the light blue one", "the drink"} <= water
    assert all(e.detail == 1 for e in least_detailed_unique(0, context, catalog))
    # The cat is the only one of its kind: its category alone is enough.
    assert "the cat" in {e.text for e in least_detailed_unique(2, context, catalog)}


def test_two_condiment_bottles_sharing_most_attributes(make_scene, catalog: Catalog) -> None:
    # Soy sauce and mustard: both small bottles, condiments, with a red cap.
    context = make_scene(("soy_sauce_bottle", (0.0, 0.1, 0.0)), ("mustard_bottle", (0.0, -0.1, 0.0)))
    soy = least_detailed_unique(0, context, catalog)
    texts = {e.text for e in soy}
    assert "the black one" in texts
    assert not texts & {"the bottle", "the condiment", "the small bottle", "the bottle with the red cap"}
    for expression in soy:
        assert candidates(expression, context, catalog) == (0,)


def test_composed_oddities_are_dropped(catalog: Catalog) -> None:
    texts = {e.text for e in usable_expressions(catalog["red_cup"])}
    assert "the plastic plastic cup" not in texts
    assert "the red cup" in texts


def _twin_cans(make_scene, view: str = "front"):
    # Two identical cans: no attribute tells them apart; a mug between them.
    return make_scene(
        ("cola_can", (0.0, -0.15, 0.0)),
        ("cola_can", (0.0, 0.15, 0.0)),
        ("white_mug", (0.0, 0.0, 0.0)),
        view=view,
    )


def test_spatial_relations_from_the_front(make_scene, catalog: Catalog) -> None:
    context = _twin_cans(make_scene)
    can = Expression("the can", (("category", "can"),))
    assert candidates(can, context, catalog) == (0, 1)
    # From the front camera (at +x, looking at -x) the viewer's right is world +y.
    assert candidates(Reference("the leftmost can", can, "leftmost"), context, catalog) == (0,)
    assert candidates(Reference("the rightmost can", can, "rightmost"), context, catalog) == (1,)
    assert candidates(Reference("the can left of the mug", can, "left_of", 2), context, catalog) == (0,)
    assert candidates(Reference("the can right of the mug", can, "right_of", 2), context, catalog) == (1,)
    assert candidates(Reference("the can in front of the mug", can, "in_front_of", 2), context, catalog) == ()


def test_left_and_right_swap_for_the_back_view(make_scene, catalog: Catalog) -> None:
    context = _twin_cans(make_scene, view="back")
    can = Expression("the can", (("category", "can"),))
    assert candidates(Reference("the leftmost can", can, "leftmost"), context, catalog) == (1,)
    assert candidates(Reference("the can right of the mug", can, "right_of", 2), context, catalog) == (0,)


def test_front_and_back_follow_the_viewer(make_scene, catalog: Catalog) -> None:
    # Front camera at +x: larger x is nearer the viewer.
    context = make_scene(
        ("cola_can", (0.15, 0.0, 0.0)), ("cola_can", (-0.15, 0.0, 0.0)), ("white_mug", (0.0, 0.02, 0.0))
    )
    can = Expression("the can", (("category", "can"),))
    assert candidates(Reference("the can in front", can, "frontmost"), context, catalog) == (0,)
    assert candidates(Reference("the can at the back", can, "backmost"), context, catalog) == (1,)
    assert candidates(Reference("the can behind the mug", can, "behind", 2), context, catalog) == (1,)
    assert candidates(Reference("the can in front of the mug", can, "in_front_of", 2), context, catalog) == (
        0,
    )


def test_twins_get_a_unique_spatial_reference(make_scene, catalog: Catalog) -> None:
    context = _twin_cans(make_scene)
    for seed in range(10):
        ref = choose_reference(0, context, catalog, np.random.default_rng(seed))
        assert ref.relation
        assert candidates(ref, context, catalog) == (0,)


def test_side_by_side_twins_are_not_told_apart_by_a_tiny_offset(make_scene, catalog: Catalog) -> None:
    # 1 cm apart laterally: "the leftmost can" would not convince a person.
    context = make_scene(("cola_can", (0.1, 0.0, 0.0)), ("cola_can", (-0.1, 0.01, 0.0)))
    can = Expression("the can", (("category", "can"),))
    assert candidates(Reference("the leftmost can", can, "leftmost"), context, catalog) == (0, 1)


def test_identical_objects_in_the_same_place_cannot_be_referred_to(make_scene, catalog: Catalog) -> None:
    context = make_scene(("cola_can", (0.0, 0.0, 0.0)), ("cola_can", (0.0, 0.0, 0.0)))
    with pytest.raises(LanguageError, match="uniquely"):
        choose_reference(0, context, catalog, np.random.default_rng(0))


def test_reference_round_trips_through_a_dict(catalog: Catalog) -> None:
    ref = Reference("the can left of the mug", Expression("the can", (("category", "can"),)), "left_of", 2)
    assert Reference.from_dict(ref.to_dict()) == ref


def test_fast_satisfies_agrees_with_the_catalog(catalog: Catalog) -> None:
    from toolkit.language.references import satisfies

    expressions = {e.text: e for o in catalog for e in o.expressions}.values()
    for obj in catalog:
        for expression in expressions:
            assert satisfies(obj, expression) == obj.satisfies(expression), (obj.id, expression.text)
