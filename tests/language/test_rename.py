"""Renaming: expression spans replaced by names, offsets fixed, labels recomputed."""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.errors import LanguageError
from toolkit.language.generator import GeneratorConfig, InstructionGenerator
from toolkit.language.names import NameBank
from toolkit.language.records import EntitySpan, Instruction
from toolkit.language.rename import rename
from toolkit.sim.catalog import Catalog


def _cup_on_tray() -> Instruction:
    text = "Put the red cup on the tray, please"
    return Instruction(
        text=text,
        instruction_class="pick-and-place",
        spans=(EntitySpan(4, 15, "src", 0, (0,)), EntitySpan(19, 27, "dst", 1, (1, 2))),
        ambiguity="multiple_candidates",
        src_index=0,
        dst_index=1,
        meta={"references": [None, None], "span_labels": ["unambiguous", "multiple_candidates"]},
    )


@pytest.mark.parametrize("name", ["Zoë", "太郎", "Maru chan", "X"])
def test_renaming_the_src_moves_later_spans(name: str) -> None:
    renamed = rename(_cup_on_tray(), {0: name})
    assert renamed.text == f"Put {name} on the tray, please"
    src, dst = renamed.spans
    assert (src.text_in(renamed.text), src.entity_type, src.object_index) == (name, "name", 0)
    assert dst.text_in(renamed.text) == "the tray" and dst.entity_type == "dst"
    assert renamed.ambiguity == "multiple_candidates"  # the dst is still ambiguous
    assert renamed.name == name


def test_renaming_the_ambiguous_span_makes_the_instruction_unambiguous() -> None:
    renamed = rename(_cup_on_tray(), {1: "ミケ"})
    assert renamed.text == "Put the red cup on ミケ, please"
    assert renamed.spans[1].candidates == (1,)
    assert renamed.ambiguity == "unambiguous"
    assert renamed.meta["renamed_from"] == _cup_on_tray().text


def test_renaming_both_spans() -> None:
    renamed = rename(_cup_on_tray(), {0: "Jürgen", 1: "はなこ"})
    assert renamed.text == "Put Jürgen on はなこ, please"
    assert [s.text_in(renamed.text) for s in renamed.spans] == ["Jürgen", "はなこ"]
    assert renamed.meta["names"] == {"0": "Jürgen", "1": "はなこ"}


def test_renaming_an_object_without_a_span_is_an_error() -> None:
    with pytest.raises(LanguageError, match="no src/dst span"):
        rename(_cup_on_tray(), {5: "Kenji"})
    with pytest.raises(LanguageError, match="empty name"):
        rename(_cup_on_tray(), {0: " "})


def test_renaming_generated_instructions(mixed_scene, catalog: Catalog) -> None:
    generator = InstructionGenerator(catalog, GeneratorConfig(ambiguous_rate=0.0), names=NameBank(1))
    rng = np.random.default_rng(5)
    for _ in range(40):
        instruction = generator.pick_and_place(mixed_scene, rng)
        names = {instruction.src_index: "Zoë", instruction.dst_index: "太郎"}
        renamed = rename(instruction, {k: v for k, v in names.items() if k is not None})
        assert [s.text_in(renamed.text) for s in renamed.spans] == [
            names[s.object_index] for s in instruction.spans if s.object_index is not None
        ]
        assert renamed.ambiguity == "unambiguous"
