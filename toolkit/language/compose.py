"""Assembling an instruction's surface text: determiners, politeness, capitals, punctuation, spans.

Every variation is applied before or while the template is filled, so span
offsets come out of `templates.fill` exact; the only edit after filling is
upper-casing the first character, done only where it keeps the length.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from toolkit.language.records import EntitySpan
from toolkit.language.references import Reference
from toolkit.language.templates import Template, fill

# (prefix, ending) for imperative templates; a question prefix wants a "?".
_POLITE_PREFIXES = (
    ("please ", "."),
    ("please, ", "."),
    ("could you ", "?"),
    ("can you ", "?"),
    ("will you ", "?"),
    ("would you please ", "?"),
    ("robot, ", "."),
    ("okay, ", "."),
    ("now ", "."),
    ("hey robot, ", "."),
    ("could you please ", "?"),
    ("I need you to ", "."),
)
_POLITE_SUFFIXES = (" please", ", please", ", thanks", ", thank you", " for me")
_DEICTIC = ("it", "this", "that", "this one", "that one", "this thing")


@dataclass(frozen=True)
class Slot:
    """What fills one placeholder, and how its span is typed (entity_type None: no span)."""

    placeholder: str
    text: str
    entity_type: str | None = None
    object_index: int | None = None
    candidates: tuple[int, ...] = ()
    reference: Mapping[str, Any] | None = None
    label: str = "unambiguous"


@dataclass(frozen=True)
class Composed:
    text: str
    spans: tuple[EntitySpan, ...]
    references: list[dict[str, Any] | None]
    labels: list[str]


@dataclass(frozen=True)
class SurfaceStyle:
    """Rates of surface variation (probabilities in [0, 1])."""

    politeness_rate: float = 0.35
    article_variation: float = 0.25
    capitalise_rate: float = 0.8
    period_rate: float = 0.6


def render_reference(
    reference: Reference, rng: np.random.Generator, *, style: SurfaceStyle, deictic: bool = False
) -> str:
    """The phrase as it appears in text: "the red cup", "red cup", "that red cup", "this"..."""
    if reference.text == "it":
        return _DEICTIC[int(rng.integers(len(_DEICTIC)))] if deictic else "it"
    # "the red one" needs its article; relational phrases read oddly without it.
    fixed = reference.relation or reference.text.endswith(" one") or not reference.text.startswith("the ")
    if fixed or rng.random() >= style.article_variation:
        return reference.text
    noun = reference.text.removeprefix("the ")
    return [noun, f"that {noun}", f"this {noun}"][int(rng.integers(3))]


def compose(
    template: Template,
    slots: Sequence[Slot],
    rng: np.random.Generator,
    *,
    style: SurfaceStyle,
    extra: Mapping[str, str] | None = None,
) -> Composed:
    """Fill a template with slots (+ untyped `extra` values); spans sorted by start."""
    prefix, suffix, ending = _politeness(template, rng, style)
    values = {**(extra or {}), **{s.placeholder: s.text for s in slots}}
    text_body = template.text
    if prefix and text_body[:1].isupper() and not text_body.startswith("I "):
        text_body = text_body[0].lower() + text_body[1:]
    filled = fill(
        Template(
            template.id, template.instruction_class, template.split, template.style, text_body, template.kind
        ),
        values,
        prefix=prefix,
        suffix=suffix + ending,
    )
    text = filled.text
    typed: list[tuple[EntitySpan, dict[str, Any] | None, str]] = []
    for slot in slots:
        if slot.entity_type is None:
            continue
        for start, end in filled.slots.get(slot.placeholder, ()):
            span = EntitySpan(start, end, slot.entity_type, slot.object_index, slot.candidates)
            typed.append((span, None if slot.reference is None else dict(slot.reference), slot.label))
    typed.sort(key=lambda item: item[0].start)
    first_is_name = bool(typed) and typed[0][0].start == 0 and typed[0][0].entity_type == "name"
    if text and not first_is_name and rng.random() < style.capitalise_rate and len(text[0].upper()) == 1:
        text = text[0].upper() + text[1:]
    return Composed(
        text=text,
        spans=tuple(t[0] for t in typed),
        references=[t[1] for t in typed],
        labels=[t[2] for t in typed],
    )


def _politeness(template: Template, rng: np.random.Generator, style: SurfaceStyle) -> tuple[str, str, str]:
    """(prefix, suffix, ending) for a template; text already ending in punctuation is left alone."""
    if template.text.endswith(("?", "!", ".")):
        return "", "", ""
    plain_end = "." if rng.random() < style.period_rate else ""
    if template.style != "imperative" or rng.random() >= style.politeness_rate:
        return "", "", plain_end
    if rng.random() < 0.6:
        prefix, ending = _POLITE_PREFIXES[int(rng.integers(len(_POLITE_PREFIXES)))]
        return prefix, "", ending if rng.random() < 0.8 else ""
    return "", _POLITE_SUFFIXES[int(rng.integers(len(_POLITE_SUFFIXES)))], plain_end


def pluralise(noun: str) -> str:
    """English plural of a catalog category ("box" -> "boxes", "tray" -> "trays")."""
    if noun.endswith(("s", "x", "ch", "sh")):
        return noun + "es"
    if noun.endswith("y") and len(noun) > 1 and noun[-2] not in "aeiou":
        return noun[:-1] + "ies"
    return noun + "s"


_COUNT_WORDS = ("no", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten")


def count_phrase(count: int, noun: str, rng: np.random.Generator) -> tuple[str, str]:
    """("three bottles", "are") or ("a bottle", "is") for a true count."""
    if count == 1:
        article = "an " if noun[:1] in "aeiou" else "a "
        return (article if rng.random() < 0.6 else "one ") + noun, "is"
    word = _COUNT_WORDS[count] if count < len(_COUNT_WORDS) else str(count)
    return f"{word} {pluralise(noun)}", "are"
