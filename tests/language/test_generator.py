"""The instruction generator: classes, spans, targets, names, splits, determinism, bad input."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from toolkit.errors import ConfigError, LanguageError
from toolkit.language.context import SceneContext
from toolkit.language.generator import GeneratorConfig, InstructionGenerator
from toolkit.language.names import NameBank
from toolkit.language.negatives import NEGATIVE_MIX
from toolkit.language.records import INSTRUCTION_CLASSES, Instruction
from toolkit.language.references import Reference
from toolkit.language.templates import default_templates
from toolkit.sim.catalog import Catalog


@pytest.fixture(scope="module")
def names() -> NameBank:
    return NameBank(0)


def _generator(catalog: Catalog, names: NameBank, **config: object) -> InstructionGenerator:
    return InstructionGenerator(catalog, GeneratorConfig(**config), names=names)  # type: ignore[arg-type]


def _span_matches_reference(span_text: str, raw: dict, *, deictic: bool) -> bool:
    text = span_text[0].lower() + span_text[1:]
    ref = Reference.from_dict(raw)
    if ref.text == "it":
        return text in ({"it", "this", "that", "this one", "that one", "this thing"} if deictic else {"it"})
    noun = ref.text.removeprefix("the ")
    return text in {ref.text, noun, f"that {noun}", f"this {noun}"}


def test_every_class_and_every_span_type_is_produced(mixed_scene: SceneContext, catalog, names) -> None:
    out = _generator(catalog, names).generate(mixed_scene, np.random.default_rng(0), 300)
    assert {i.instruction_class for i in out} == set(INSTRUCTION_CLASSES)
    assert {s.entity_type for i in out for s in i.spans} == {"name", "object_to_be_named", "src", "dst"}
    share = sum(i.instruction_class == "pick-and-place" for i in out) / len(out)
    assert 0.6 < share < 0.8  # 1 - naming_rate - negative_rate = 0.7


def test_spans_match_the_text_and_the_targets(mixed_scene: SceneContext, catalog, names) -> None:
    for instruction in _generator(catalog, names, name_rate=0.5).generate(
        mixed_scene, np.random.default_rng(1), 300
    ):
        refs = instruction.meta["references"]
        assert len(refs) == len(instruction.spans)
        for span, raw in zip(instruction.spans, refs, strict=True):
            assert 0 <= span.start < span.end <= len(instruction.text)
            piece = span.text_in(instruction.text)
            assert piece == piece.strip()
            if span.entity_type == "name":
                assert piece in {instruction.name, *instruction.meta.get("names", {}).values()}
            else:
                assert _span_matches_reference(piece, raw, deictic=span.entity_type == "object_to_be_named")
        if instruction.instruction_class == "pick-and-place":
            roles = {s.entity_type: s.object_index for s in instruction.spans if s.entity_type != "name"}
            assert roles.get("src", instruction.src_index) == instruction.src_index
            assert instruction.src_index is not None and instruction.src_index != instruction.dst_index
            assert catalog[mixed_scene.object(instruction.src_index).catalog_id].graspable
        if instruction.instruction_class == "naming-object":
            (obj,) = [s for s in instruction.spans if s.entity_type == "object_to_be_named"]
            assert obj.object_index == instruction.named_index


def test_same_seed_same_instructions(mixed_scene: SceneContext, catalog, names) -> None:
    def run(seed: int) -> list[dict]:
        generator = _generator(catalog, NameBank(0))
        return [i.to_dict() for i in generator.generate(mixed_scene, np.random.default_rng(seed), 60)]

    assert run(7) == run(7)
    assert run(7) != run(8)


def test_round_trip_through_dicts(mixed_scene: SceneContext, catalog, names) -> None:
    for instruction in _generator(catalog, names).generate(mixed_scene, np.random.default_rng(2), 50):
        assert Instruction.from_dict(instruction.to_dict()) == instruction


def test_names_are_fixed_per_object_and_unique(mixed_scene: SceneContext, catalog, names) -> None:
    out = _generator(catalog, names, name_rate=1.0, naming_rate=0.3).generate(
        mixed_scene, np.random.default_rng(3), 200
    )
    by_object: dict[int, set[str]] = {}
    for instruction in out:
        if instruction.instruction_class == "naming-object" and instruction.named_index is not None:
            by_object.setdefault(instruction.named_index, set()).add(str(instruction.name))
        for key, name in instruction.meta.get("names", {}).items():
            by_object.setdefault(int(key), set()).add(name)
    assert all(len(v) == 1 for v in by_object.values())
    flat = [next(iter(v)) for v in by_object.values()]
    assert len(flat) == len(set(flat)) >= 4


def test_hidden_objects_are_never_targets(mixed_scene: SceneContext, catalog, names) -> None:
    hidden = dataclasses.replace(mixed_scene.objects[3], visible=False, visible_fraction=0.1)
    context = dataclasses.replace(
        mixed_scene, objects=(*mixed_scene.objects[:3], hidden, *mixed_scene.objects[4:])
    )
    for instruction in _generator(catalog, names).generate(context, np.random.default_rng(4), 150):
        assert 3 not in {instruction.src_index, instruction.dst_index, instruction.named_index}
        assert all(s.object_index != 3 for s in instruction.spans)


def test_eval_split_uses_only_held_out_templates(mixed_scene: SceneContext, catalog, names) -> None:
    eval_ids = {t.id for t in default_templates().templates if t.split == "eval"} | {"rn-faker"}
    out = _generator(catalog, names, split="eval", negative_rate=0.3).generate(
        mixed_scene, np.random.default_rng(5), 150
    )
    assert {i.template_id for i in out} <= eval_ids


def test_every_negative_kind(mixed_scene: SceneContext, catalog, names) -> None:
    generator = _generator(catalog, names)
    rng = np.random.default_rng(6)
    for kind, _ in NEGATIVE_MIX:
        for _ in range(15):
            instruction = generator._negatives.make(mixed_scene, rng, kind=kind)
            assert instruction.instruction_class == "instruction-not-supported"
            assert instruction.ambiguity == "unambiguous"
            assert instruction.text.strip()
            if instruction.meta["kind"] == "nonexistent":
                missing = [s for s in instruction.spans if s.object_index is None]
                assert len(missing) == 1 and missing[0].candidates == ()
            if kind in {"description", "random"}:
                assert instruction.spans == ()


def test_forced_ambiguity_and_explicit_targets(mixed_scene: SceneContext, catalog, names) -> None:
    generator = _generator(catalog, names)
    rng = np.random.default_rng(7)
    for label in ("unambiguous", "multiple_candidates", "incorrect_reference"):
        instruction = generator.pick_and_place(mixed_scene, rng, src=0, dst=3, ambiguity=label)
        assert (instruction.src_index, instruction.dst_index, instruction.ambiguity) == (0, 3, label)
    with pytest.raises(LanguageError, match="not graspable"):
        generator.pick_and_place(mixed_scene, rng, src=3)
    with pytest.raises(LanguageError, match="different"):
        generator.pick_and_place(mixed_scene, rng, src=0, dst=0)
    with pytest.raises(LanguageError, match="ambiguity must be"):
        generator.pick_and_place(mixed_scene, rng, ambiguity="vague")


def test_one_object_scene_says_it(make_scene, catalog, names) -> None:
    context = make_scene(("rubber_duck", (0.0, 0.0, 0.0)))
    generator = _generator(catalog, names)
    naming = generator.naming(context, np.random.default_rng(8), target=0, name="Maru chan")
    (obj,) = [s for s in naming.spans if s.entity_type == "object_to_be_named"]
    assert obj.text_in(naming.text).lower() in {"it", "this", "that", "this one", "that one", "this thing"}
    # No second object to place onto: generate() falls back to naming and negatives.
    out = generator.generate(context, np.random.default_rng(9), 30)
    assert {i.instruction_class for i in out} <= {"naming-object", "instruction-not-supported"}


def test_empty_scene_is_a_clear_error(make_scene, mixed_scene: SceneContext, catalog, names) -> None:
    generator = _generator(catalog, names)
    nothing_visible = dataclasses.replace(
        mixed_scene, objects=tuple(dataclasses.replace(o, visible=False) for o in mixed_scene.objects)
    )
    for context in (make_scene(), nothing_visible):
        with pytest.raises(LanguageError, match="no visible object"):
            generator.generate(context, np.random.default_rng(0), 5)
        with pytest.raises(LanguageError, match="no visible object"):
            generator.negative(context, np.random.default_rng(0))


@pytest.mark.parametrize(
    "bad", [{"naming_rate": 1.5}, {"split": "test"}, {"naming_rate": 0.7, "negative_rate": 0.5}]
)
def test_bad_config_is_rejected(bad: dict) -> None:
    with pytest.raises(ConfigError):
        GeneratorConfig(**bad)


def test_destinations_are_where_the_source_can_rest(mixed_scene: SceneContext, catalog, names) -> None:
    generator = _generator(catalog, names, stress_share=0.0)
    supports = generator.supports
    for k in range(80):
        made = generator.pick_and_place(mixed_scene, np.random.default_rng(k))
        assert made.src_index is not None and made.dst_index is not None
        src_id = mixed_scene.object(made.src_index).catalog_id
        dst_id = mixed_scene.object(made.dst_index).catalog_id
        # The bowl is the only place in this scene that anything fits.
        assert dst_id == "white_bowl" and made.placement == supports.placement(src_id, dst_id) == "in"


def test_the_stress_share_draws_awkward_destinations(mixed_scene: SceneContext, catalog, names) -> None:
    forced = _generator(catalog, names).pick_and_place(mixed_scene, np.random.default_rng(0), stress=True)
    assert forced.placement == "awkward"
    assert mixed_scene.object(forced.dst_index or 0).catalog_id != "white_bowl"
    drawn = [
        _generator(catalog, names, stress_share=0.3).pick_and_place(mixed_scene, np.random.default_rng(k))
        for k in range(200)
    ]
    share = sum(i.placement == "awkward" for i in drawn) / len(drawn)
    assert 0.2 < share < 0.4
    assert Instruction.from_dict(forced.to_dict()).placement == "awkward"


def test_a_view_without_a_fitting_destination(make_scene, catalog, names) -> None:  # type: ignore[no-untyped-def]
    scene = make_scene(("apple", (0.0, 0.1, 0.0)), ("cola_can", (0.0, -0.1, 0.0)))
    generator = _generator(catalog, names, stress_share=0.0)
    with pytest.raises(LanguageError, match="no visible pair with a fitting destination"):
        generator.pick_and_place(scene, np.random.default_rng(0), stress=False)
    # Not forced: what the view allows, marked as such.
    assert generator.pick_and_place(scene, np.random.default_rng(0)).placement == "awkward"


def test_extra_templates_join_the_shipped_ones(mixed_scene: SceneContext, catalog, names, tmp_path) -> None:
    extra = tmp_path / "extra.toml"
    extra.write_text(
        '[[group]]\nclass = "pick-and-place"\nsplit = "train"\nstyle = "statement"\n'
        'templates = [["xx-001", "{src} >> {dst}"]]\n',
        encoding="utf-8",
    )
    config = GeneratorConfig(extra_templates=str(extra))
    assert len(config.templates()) == len(default_templates()) + 1
    rng = np.random.default_rng(0)
    used = [i for i in InstructionGenerator(catalog, config, names=names).generate(mixed_scene, rng, 400)
            if i.template_id == "xx-001"]
    # One pick-and-place template among the training split's: used, spans and all.
    assert used and all(" >> " in i.text for i in used)
    assert all({s.entity_type for s in i.spans} <= {"src", "dst", "name"} for i in used)
    shipped = _generator(catalog, names).generate(mixed_scene, np.random.default_rng(0), 400)
    assert not any(i.template_id == "xx-001" for i in shipped)


def test_extra_templates_that_are_missing_or_clash_are_refused(tmp_path) -> None:
    with pytest.raises(ConfigError, match=r"extra_templates: cannot read templates .*nowhere\.toml"):
        GeneratorConfig(extra_templates=str(tmp_path / "nowhere.toml"))
    clash = tmp_path / "clash.toml"
    clash.write_text(
        '[[group]]\nclass = "pick-and-place"\nsplit = "train"\nstyle = "statement"\n'
        'templates = [["pp-001", "{src} >> {dst}"]]\n',
        encoding="utf-8",
    )
    with pytest.raises(ConfigError, match="pp-001 are in both template sets"):
        GeneratorConfig(extra_templates=str(clash))
