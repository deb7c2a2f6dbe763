"""Role choice from I-MDETR's phrases, and the system's refusal paths."""

from __future__ import annotations

import dataclasses

from toolkit.model.records import TypedPhrase
from toolkit.trials.system import assign_roles


def _p(text: str, start: int, kind: str, score: float = 0.9) -> TypedPhrase:
    return TypedPhrase(text, start, start + len(text), kind, score, (0.0, 0.0, 1.0, 1.0), 0.5, 0)


def test_typed_phrases_take_their_roles_and_the_most_probable_wins() -> None:
    roles = assign_roles(
        [_p("the can", 4, "src", 0.6), _p("the tray", 16, "dst"), _p("the cup", 30, "src", 0.8)]
    )
    assert roles["src"] is not None and roles["src"].text == "the cup"
    assert roles["dst"] is not None and roles["dst"].text == "the tray"


def test_a_name_takes_the_role_no_typed_phrase_filled() -> None:
    roles = assign_roles([_p("the tray", 20, "dst"), _p("Bob", 4, "name")])
    assert roles["src"] is not None and roles["src"].text == "Bob"
    roles = assign_roles([_p("the can", 4, "src"), _p("Юлий", 16, "name")])
    assert roles["dst"] is not None and roles["dst"].text == "Юлий"


def _named(text: str, start: int, role: str, role_score: float) -> TypedPhrase:
    return dataclasses.replace(_p(text, start, "name"), role=role, role_score=role_score)


def test_two_names_take_the_roles_the_role_head_gives_them() -> None:
    # "Юлий needs Ian": the destination first.
    roles = assign_roles([_named("Юлий", 0, "dst", 0.97), _named("Ian", 11, "src", 0.9)])
    assert roles["src"] is not None and roles["src"].text == "Ian"
    assert roles["dst"] is not None and roles["dst"].text == "Юлий"
    # Both read as src: the joint assignment still gives each name one role, the surer one keeping src.
    roles = assign_roles([_named("Юлий", 0, "src", 0.6), _named("Ian", 11, "src", 0.95)])
    assert roles["src"] is not None and roles["src"].text == "Ian"
    assert roles["dst"] is not None and roles["dst"].text == "Юлий"


def test_one_free_role_goes_to_the_name_most_probably_in_it() -> None:
    roles = assign_roles(
        [_p("the tray", 30, "dst"), _named("Ian", 4, "src", 0.9), _named("Bo", 12, "dst", 0.8)]
    )
    assert roles["src"] is not None and roles["src"].text == "Ian"


def test_without_a_role_head_two_names_take_the_roles_in_text_order() -> None:
    roles = assign_roles([_p("Юлий", 22, "name", 0.99), _p("Ian", 9, "name", 0.5)])
    assert roles["src"] is not None and roles["src"].text == "Ian"
    assert roles["dst"] is not None and roles["dst"].text == "Юлий"


def test_a_missing_role_stays_empty() -> None:
    assert assign_roles([_p("the can", 4, "src")])["dst"] is None
    assert assign_roles([]) == {"src": None, "dst": None}
