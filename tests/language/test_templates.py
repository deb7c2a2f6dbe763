"""Templates: the shipped set's size and held-out split, validation errors, exact fill spans."""

from __future__ import annotations

import pytest

from toolkit.errors import LanguageError
from toolkit.language.records import INSTRUCTION_CLASSES
from toolkit.language.templates import Template, default_templates, fill, parse_templates


def test_about_200_templates_with_a_held_out_eval_share_per_class() -> None:
    templates = default_templates()
    assert 190 <= len(templates) <= 230
    for cls, counts in templates.counts().items():
        share = counts["eval"] / (counts["eval"] + counts["train"])
        assert 0.19 <= share <= 0.26, (cls, counts)
    assert set(templates.counts()) == set(INSTRUCTION_CLASSES)


def test_train_and_eval_phrasings_do_not_overlap() -> None:
    templates = default_templates()
    for cls in INSTRUCTION_CLASSES:
        train = {t.text for t in templates.select(cls, "train")}
        held_out = {t.text for t in templates.select(cls, "eval")}
        assert not train & held_out


_BAD = """
[[group]]
class = "pick-and-place"
split = "train"
style = "imperative"
templates = [["pp-x1", "put {src} on {dts}"]]
"""


def test_unknown_placeholder_names_it_and_the_template_id() -> None:
    with pytest.raises(LanguageError, match=r"pp-x1.*\{dts\}"):
        parse_templates(_BAD)


def test_unknown_placeholder_at_fill_time_is_reported_too() -> None:
    bad = Template("nm-x", "naming-object", "train", "statement", "{object} is {nmae}")
    with pytest.raises(LanguageError, match=r"nm-x.*\{nmae\}"):
        fill(bad, {"object": "it", "name": "Maru"})


def test_missing_required_placeholder_is_rejected() -> None:
    text = _BAD.replace("put {src} on {dts}", "put {src} down")
    with pytest.raises(LanguageError, match="needs"):
        parse_templates(text)


@pytest.mark.parametrize("name", ["Maru chan", "Zoë", "太郎", "민준"])
def test_fill_spans_cover_the_values(name: str) -> None:
    template = Template("nm-t", "naming-object", "train", "statement", "the name of {object} is {name}")
    filled = fill(template, {"object": "that toy", "name": name}, prefix="okay, ", suffix=".")
    (obj_span,), (name_span,) = filled.slots["object"], filled.slots["name"]
    assert filled.text[obj_span[0] : obj_span[1]] == "that toy"
    assert filled.text[name_span[0] : name_span[1]] == name
    assert filled.text.endswith(name + ".")
