"""Name spans in every script of the name bank: generator text -> MiniLM offsets -> phrase decoding.

A name span must be exactly the name: never the punctuation or the space
beside it ("This one is Юлий, remember that." names `Юлий`), whatever the
script, also when the tags run one token too far onto the punctuation.
"""

from __future__ import annotations

import functools
from collections.abc import Iterator

import numpy as np
import pytest

from toolkit.language.context import SceneContext, hand_built_context
from toolkit.language.generator import GeneratorConfig, InstructionGenerator
from toolkit.language.names import LOCALES, NameBank, has_clean_edges
from toolkit.language.records import EntitySpan, Instruction
from toolkit.language.rename import rename
from toolkit.language.templates import TemplateSet, default_templates
from toolkit.model.phrase_decoding import decode_phrases
from toolkit.model.records import BIO_TAGS
from toolkit.model.spans import IGNORE_INDEX, bio_targets
from toolkit.model.text_encoder import CharSpan, TextEncoder
from toolkit.sim.cameras import default_camera_poses, world_from_camera
from toolkit.sim.catalog import default_catalog

PER_SOURCE = 4


@pytest.fixture(scope="module")
def encoder() -> TextEncoder:
    return TextEncoder(d_model=8, max_tokens=512, freeze=True, dropout=0.0)


@pytest.fixture(scope="module")
def context() -> SceneContext:
    pose = next(p for p in default_camera_poses() if p.name == "front")
    camera = world_from_camera(np.asarray(pose.pos_m), pose.world_from_mjcam_rotation())
    return hand_built_context(
        [("cola_can", (0.0, 0.1, 0.0)), ("white_bowl", (-0.12, 0.0, 0.0)), ("apple", (0.1, -0.1, 0.0))],
        world_from_camera=camera,
        view="front",
    )


@pytest.fixture(scope="module")
def generators() -> list[InstructionGenerator]:
    """One generator per naming template (train and eval), and one of all templates for pick-and-place."""
    catalog, bank = default_catalog(), NameBank(0)
    templates = default_templates()
    out = [
        InstructionGenerator(catalog, GeneratorConfig(split="all"), names=bank, templates=TemplateSet((t,)))
        for t in templates.select("naming-object", "all")
    ]
    return [*out, InstructionGenerator(catalog, GeneratorConfig(split="all"), names=bank)]


@functools.cache
def names_by_script() -> dict[str, list[str]]:
    """A few names of every source of the bank (each faker locale, the curated and composed ones)."""
    bank = NameBank(0)
    out: dict[str, list[str]] = {}
    for entry in bank.entries:
        out.setdefault(entry.source, [])
        if len(out[entry.source]) < PER_SOURCE:
            out[entry.source].append(entry.name)
    out["curated"] = [n for n in bank.names if n in ("Zoë", "太郎", "はなこ", "ミケ", "민준", "Łucja")]
    out["extra"] = ["Юлий", "Maru chan", "Tofu Jr", "Zoe\u0301"]
    return out


def test_the_bank_covers_every_script() -> None:
    sources = set(names_by_script())
    assert set(LOCALES) <= sources and {"curated", "composed"} <= sources
    assert all(has_clean_edges(n) for n in NameBank(0).names)
    assert not has_clean_edges("Pochi Jr.") and not has_clean_edges("¡Ana") and has_clean_edges("Zoe\u0301")


def _instructions(
    generators: list[InstructionGenerator], context: SceneContext, name: str, seed: int
) -> Iterator[Instruction]:
    """The name in every naming template, and as the source and the destination of pick-and-place."""
    *naming, everything = generators
    for generator in naming:
        yield generator.naming(context, np.random.default_rng(seed), target=0, name=name)
    for k in range(4):
        made = everything.pick_and_place(context, np.random.default_rng(seed + k), src=2, dst=1)
        yield rename(made, {2 if k % 2 else 1: name})


def _tag_probs(char_spans: tuple[CharSpan, ...], text: str, gold: Instruction, *, widen: bool) -> np.ndarray:
    """Confident tag probabilities for the gold phrases; `widen` runs each name's tag over the
    punctuation-only tokens next to it, as an unsure model may."""
    phrases = [(s.start, s.end, s.entity_type) for s in gold.spans]
    tags = bio_targets(char_spans, phrases)
    if widen:
        for s in gold.spans:
            if s.entity_type != "name":
                continue
            for k, sp in enumerate(char_spans):
                if sp is None or any(ch.isalnum() for ch in text[sp[0] : sp[1]]):
                    continue
                if sp[0] == s.end or sp[1] == s.start:
                    tags[k] = BIO_TAGS.index("I-name") if sp[0] == s.end else BIO_TAGS.index("B-name")
    probs = np.full((len(char_spans), len(BIO_TAGS)), 0.02)
    for k, tag in enumerate(tags):
        probs[k, 0 if tag == IGNORE_INDEX else tag] = 1.0
    return probs / probs.sum(axis=1, keepdims=True)


@pytest.mark.parametrize("source", sorted(names_by_script()))
def test_name_spans_are_exactly_the_name(
    source: str, encoder: TextEncoder, context: SceneContext, generators: list[InstructionGenerator]
) -> None:
    checked = 0
    for seed, name in enumerate(names_by_script()[source]):
        for instruction in _instructions(generators, context, name, seed):
            text = instruction.text
            char_spans = encoder.tokenize([text]).char_spans[0]
            gold = {(s.start, s.end) for s in instruction.spans if s.entity_type == "name"}
            for widen in (False, True):
                decoded = decode_phrases(
                    _tag_probs(char_spans, text, instruction, widen=widen),
                    char_spans,
                    text,
                    instruction.instruction_class,
                )
                names = {(d.start, d.end) for d in decoded if d.entity_type == "name"}
                assert names == gold, f"{text!r} (widened: {widen}): {[text[a:b] for a, b in names]}"
                assert {text[a:b] for a, b in names} <= {name, *instruction.meta.get("names", {}).values()}
                checked += 1
    assert checked >= 2 * len(names_by_script()[source]) * len(generators)


def test_the_example_of_the_issue(encoder: TextEncoder) -> None:
    text = "This one is Юлий, remember that."
    start = text.index("Юлий")
    char_spans = encoder.tokenize([text]).char_spans[0]
    gold = Instruction(
        text=text,
        instruction_class="naming-object",
        spans=(EntitySpan(0, 8, "object_to_be_named", 0), EntitySpan(start, start + 4, "name", 0)),
    )
    decoded = decode_phrases(
        _tag_probs(char_spans, text, gold, widen=True), char_spans, text, "naming-object"
    )
    assert [text[d.start : d.end] for d in decoded if d.entity_type == "name"] == ["Юлий"]
