"""Committed instruction sets: the stress set's contents, its independence from the templates, rendering."""

from __future__ import annotations

import json
import re
import shutil
import unicodedata
from pathlib import Path

import pytest

from toolkit.dataset.instruction_sets import materialize, read_instruction_set
from toolkit.dataset.reader import open_dataset
from toolkit.errors import DatasetError
from toolkit.language.compose import _POLITE_PREFIXES, _POLITE_SUFFIXES
from toolkit.language.names import NameBank
from toolkit.language.templates import TemplateSet, default_templates, load_templates

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "tests" / "data"
STRESS = DATA / "stress_set"
FAMILIES = {
    "command",
    "polite_request",
    "question_verb_late",
    "terse",
    "destination_first",
    "relational",
    "naming",
    "names_pick_place",
    "not_supported",
}
# Placeholders the generator fills with the instruction's own typed phrases ...
_SPAN_PLACEHOLDERS = {"src": "src", "dst": "dst", "object": "object_to_be_named", "name": "name"}
# ... and with words of its own (the rest: a few words).
_WORDS = {"prep": "(?:in|on)", "prep_to": "(?:into|onto)", "be": "(?:is|are)"}


def _scripts(name: str) -> set[str]:
    return {unicodedata.name(ch).split()[0] for ch in name if ch.isalpha()}


def _template_pattern(text: str, spans: dict[str, list[str]]) -> re.Pattern[str] | None:
    """A template as a regex with its typed placeholders set to the instruction's own phrases
    (None when the instruction lacks one of them); the others match their own words."""
    parts, pos = [], 0
    for m in re.finditer(r"\{([^{}]*)\}", text):
        parts.append(re.escape(text[pos : m.start()]))
        key = m.group(1)
        if key in _SPAN_PLACEHOLDERS:
            options = spans.get(_SPAN_PLACEHOLDERS[key], [])
            if not options:
                return None
            parts.append("(?:" + "|".join(re.escape(o) for o in options) + ")")
        else:
            parts.append(_WORDS.get(key, r"\w[\w ]*?"))
        pos = m.end()
    parts.append(re.escape(text[pos:]))
    prefixes = "|".join(re.escape(p) for p, _ in _POLITE_PREFIXES)
    suffixes = "|".join(re.escape(s) for s in _POLITE_SUFFIXES)
    return re.compile(f"(?:{prefixes})?{''.join(parts)}(?:{suffixes})?", re.IGNORECASE)


def _rows() -> list[dict]:
    return [
        json.loads(line) for line in (STRESS / "instructions.jsonl").read_text(encoding="utf-8").splitlines()
    ]


def test_the_stress_set_covers_every_family_and_every_script_of_the_name_bank() -> None:
    stress = read_instruction_set(STRESS)
    rows = _rows()
    assert len(rows) >= 80 and len(stress.rows) == len(rows)
    seen = {f for r in rows for f in r["meta"]["families"]}
    assert seen >= FAMILIES, FAMILIES - seen
    names = [r["text"][s["start"] : s["end"]] for r in rows for s in r["spans"] if s["entity_type"] == "name"]
    bank = NameBank()
    assert set(names) <= set(bank.names), set(names) - set(bank.names)
    bank_scripts = set().union(*map(_scripts, bank.names))
    assert bank_scripts <= set().union(*map(_scripts, names)), bank_scripts
    assert any(not n.isascii() and _scripts(n) == {"LATIN"} for n in names)  # diacritics
    kinds = {e.kind for e in bank.entries if e.name in set(names)}
    assert kinds == {"person", "brand", "nickname"}
    for r in rows:
        for s in r["spans"]:
            assert 0 <= s["start"] < s["end"] <= len(r["text"])
            assert r["text"][s["start"] : s["end"]].strip() == r["text"][s["start"] : s["end"]]


def _training_templates() -> TemplateSet:
    """The shipped templates and every extra phrasing file a pipeline can train on."""
    templates = default_templates()
    for path in sorted((ROOT / "pipelines").glob("*_templates.toml")):
        templates = templates.joined(load_templates(path))
    return templates


def test_no_stress_instruction_is_a_generator_template_filled_with_its_own_phrases() -> None:
    templates = _training_templates().templates
    assert any(t.id.startswith("tx-") for t in templates)  # pipelines/text_heads_templates.toml
    matches = []
    for r in _rows():
        spans: dict[str, list[str]] = {}
        for s in r["spans"]:
            spans.setdefault(s["entity_type"], []).append(r["text"][s["start"] : s["end"]])
        if r["instruction_class"] == "pick-and-place":
            # A name stands for the role it fills, as the generator writes it into {src} or {dst}.
            for role in ("src", "dst"):
                spans.setdefault(role, []).extend(spans.get("name", []))
        text = r["text"].rstrip(".?! ")
        for template in templates:
            literal = re.split(r"\{[^{}]*\}", template.text.rstrip(".?! ").lower())
            if not all(part.strip() in text.lower() for part in literal):
                continue  # a template's own words are all in any text it makes
            pattern = _template_pattern(template.text.rstrip(".?! "), spans)
            if pattern is not None and pattern.fullmatch(text):
                matches.append((r["instruction_id"], template.id, r["text"]))
    assert not matches


def test_a_set_row_about_a_scene_without_spec_is_refused(tmp_path: Path) -> None:
    bad = tmp_path / "bad"
    shutil.copytree(STRESS, bad)
    rows = _rows()
    rows[0]["scene_id"] = "s9-e0099"
    (bad / "instructions.jsonl").write_text(
        "\n".join(json.dumps(r, ensure_ascii=False) for r in rows) + "\n", encoding="utf-8"
    )
    with pytest.raises(DatasetError, match="row 1: scene 's9-e0099' has no spec"):
        read_instruction_set(bad)


@pytest.mark.slow
def test_the_stress_scenes_render_again_to_the_boxes_the_instructions_were_written_against(
    tmp_path: Path,
) -> None:
    dataset = open_dataset(materialize(STRESS, tmp_path))
    assert len(dataset) == len(_rows())
    for ins in dataset.iter_instructions():
        frame = dataset.view_frame(ins.scene_id, ins.view)
        roles = {"src": ins.src_index, "dst": ins.dst_index, "object_to_be_named": ins.named_index}
        for role, box in ins.meta["target_boxes_xyxy"].items():
            seen = frame.box_of(roles[role])  # type: ignore[arg-type]
            assert seen is not None and list(seen.box_xyxy) == box, (ins.meta["instruction_id"], role)
    # Unchanged: the second call reuses the rendering.
    assert materialize(STRESS, tmp_path) == materialize(STRESS, tmp_path)
