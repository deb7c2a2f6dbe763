"""The catalog: 60 objects, groups of look-alikes, affordances, tagged expressions."""

from __future__ import annotations

from collections import Counter

import pytest

from toolkit.errors import CatalogError, UnknownObjectError
from toolkit.sim.catalog import ATTRIBUTE_KEYS, Expression, default_catalog, parse_catalog


def test_catalog_has_sixty_objects_with_unique_ids() -> None:
    catalog = default_catalog()
    assert len(catalog) == 60
    assert len(set(catalog.ids)) == 60


def test_catalog_has_groups_of_similar_objects() -> None:
    categories = Counter(o.category for o in default_catalog())
    hypernyms = Counter(h for o in default_catalog() for h in o.hypernyms)
    assert categories["bottle"] >= 5 and categories["can"] >= 4 and categories["box"] >= 4
    assert categories["cup"] + categories["mug"] >= 4
    assert hypernyms["toy"] >= 6 and hypernyms["fruit"] >= 5 and hypernyms["container"] >= 4
    for required in ("toothbrush", "jam_jar", "notebook", "elephant_watering_can", "cat_figure", "shiba_dog"):
        assert required in default_catalog().ids


def test_every_object_states_affordances() -> None:
    catalog = default_catalog()
    assert sum(o.graspable for o in catalog) >= 40
    assert all(not o.graspable for o in catalog if o.category in ("tray", "basket", "bowl"))


def test_receptacle_is_derived_not_typed() -> None:
    text = """
[colors]
red = [1, 0, 0]

[[object]]
id = "x"
kind = "x"
category = "box"
colors = ["red"]
material = "paper"
size = "small"
shape = { template = "box", size = [0.1, 0.1, 0.1], body = "red" }
graspable = true
receptacle = "on"
"""
    with pytest.raises(CatalogError, match="derived from the shape"):
        parse_catalog(text)


@pytest.mark.parametrize("obj", list(default_catalog()), ids=lambda o: o.id)
def test_expressions_are_true_of_their_object_and_range_in_detail(obj) -> None:  # type: ignore[no-untyped-def]
    assert 10 <= len(obj.expressions) <= 30
    assert all(obj.satisfies(e) for e in obj.expressions)
    assert all(key in ATTRIBUTE_KEYS for e in obj.expressions for key, _ in e.attributes)
    details = [e.detail for e in obj.expressions]
    assert min(details) == 0 and max(details) >= 3
    assert details == sorted(details, reverse=True), "most detailed first"


def test_satisfies_tells_look_alikes_apart() -> None:
    catalog = default_catalog()
    soy, ketchup = catalog["soy_sauce_bottle"], catalog["ketchup_bottle"]
    the_bottle = Expression("the bottle", (("category", "bottle"),))
    black_bottle = Expression("the black bottle", (("color", "black"), ("category", "bottle")))
    assert soy.satisfies(the_bottle) and ketchup.satisfies(the_bottle)
    assert soy.satisfies(black_bottle) and not ketchup.satisfies(black_bottle)
    shiba = Expression("the shiba dog", (("animal", "dog"),))
    assert not catalog["cat_figure"].satisfies(shiba) and catalog["shiba_dog"].satisfies(shiba)


def test_unknown_id_names_it() -> None:
    with pytest.raises(UnknownObjectError, match="'no_such_thing'"):
        default_catalog()["no_such_thing"]


def test_malformed_catalogs_are_rejected_with_the_reason() -> None:
    with pytest.raises(CatalogError, match="no \\[\\[object\\]\\]"):
        parse_catalog("[colors]\nred = [1, 0, 0]\n")
    with pytest.raises(CatalogError, match="lacks field 'kind'"):
        parse_catalog('[colors]\nred = [1, 0, 0]\n[[object]]\nid = "x"\n')
    with pytest.raises(CatalogError, match="not valid TOML"):
        parse_catalog("[[object]\n")
