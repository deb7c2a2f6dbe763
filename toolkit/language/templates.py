"""Instruction templates: loading, validation, selection and filling with span tracking.

Templates live in `templates.toml` (see its header for placeholders and
styles). Filling a template returns the text and the character span
`[start, end)` of every placeholder it filled, so entity spans are exact by
construction, whatever the script of the filled values.
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

from toolkit.errors import LanguageError
from toolkit.language.records import INSTRUCTION_CLASSES

PLACEHOLDERS = frozenset(
    {
        "src",
        "dst",
        "prep",
        "prep_to",
        "object",
        "name",
        "src2",
        "plural",
        "count_noun",
        "be",
        "color",
    }
)
SPLITS = ("train", "eval")
SELECTABLE_SPLITS = ("train", "eval", "all")
STYLES = ("imperative", "request", "statement")
NEGATIVE_KINDS = ("non_executable", "description", "random")
# Placeholders a template of each class must contain to say what the class means.
REQUIRED = {
    "pick-and-place": frozenset({"src", "dst"}),
    "naming-object": frozenset({"object", "name"}),
    "instruction-not-supported": frozenset(),
}
_PLACEHOLDER_RE = re.compile(r"\{([^{}]*)\}")


@dataclass(frozen=True)
class Template:
    """One instruction template; `kind` is set for instruction-not-supported templates."""

    id: str
    instruction_class: str
    split: str
    style: str
    text: str
    kind: str = ""

    @property
    def placeholders(self) -> frozenset[str]:
        return frozenset(_PLACEHOLDER_RE.findall(self.text))


@dataclass(frozen=True)
class FilledTemplate:
    """A filled template: the text and where each placeholder landed ([start, end) char offsets)."""

    text: str
    slots: Mapping[str, tuple[tuple[int, int], ...]]


@dataclass(frozen=True)
class TemplateSet:
    templates: tuple[Template, ...]

    def __len__(self) -> int:
        return len(self.templates)

    def select(self, instruction_class: str, split: str, *, kind: str = "") -> tuple[Template, ...]:
        """Templates of a class (and negative kind) in a split ("train", "eval" or "all")."""
        if split not in SELECTABLE_SPLITS:
            raise LanguageError(f"unknown template split {split!r}; expected one of {SELECTABLE_SPLITS}")
        found = tuple(
            t
            for t in self.templates
            if t.instruction_class == instruction_class
            and (split == "all" or t.split == split)
            and (not kind or t.kind == kind)
        )
        if not found:
            raise LanguageError(f"no {instruction_class!r} templates (kind {kind!r}) in split {split!r}")
        return found

    def joined(self, other: TemplateSet) -> TemplateSet:
        """This set and `other`'s templates; LanguageError when an id is in both."""
        clash = sorted({t.id for t in self.templates} & {t.id for t in other.templates})
        if clash:
            raise LanguageError(f"template id(s) {', '.join(clash)} are in both template sets")
        return TemplateSet(templates=self.templates + other.templates)

    def counts(self) -> dict[str, dict[str, int]]:
        """Number of templates per class and split."""
        out: dict[str, dict[str, int]] = {c: dict.fromkeys(SPLITS, 0) for c in INSTRUCTION_CLASSES}
        for t in self.templates:
            out[t.instruction_class][t.split] += 1
        return out


@cache
def default_templates() -> TemplateSet:
    """The templates shipped with the toolkit (loaded once; immutable)."""
    text = resources.files("toolkit.language").joinpath("templates.toml").read_text(encoding="utf-8")
    return parse_templates(text)


def load_templates(path: Path) -> TemplateSet:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise LanguageError(f"cannot read templates {path}: {exc}") from exc
    return parse_templates(text)


def parse_templates(text: str) -> TemplateSet:
    """Parse and validate templates TOML: ids unique, classes/splits/styles known, placeholders known."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise LanguageError(f"templates file is not valid TOML: {exc}") from exc
    templates: list[Template] = []
    for group in raw.get("group", []):
        templates.extend(_parse_group(group))
    seen: set[str] = set()
    for t in templates:
        if t.id in seen:
            raise LanguageError(f"template id {t.id!r} appears twice")
        seen.add(t.id)
        validate_template(t)
    if not templates:
        raise LanguageError("templates file has no [[group]] of templates")
    return TemplateSet(templates=tuple(templates))


def _parse_group(group: Mapping[str, Any]) -> list[Template]:
    try:
        cls, split, style = str(group["class"]), str(group["split"]), str(group["style"])
        entries = list(group["templates"])
    except KeyError as exc:
        raise LanguageError(f"template group lacks field {exc.args[0]!r}") from None
    out = []
    for entry in entries:
        if not (isinstance(entry, list) and len(entry) == 2):
            raise LanguageError(f"template entry must be [id, text], got {entry!r}")
        out.append(
            Template(
                id=str(entry[0]),
                instruction_class=cls,
                split=split,
                style=style,
                text=str(entry[1]),
                kind=str(group.get("kind", "")),
            )
        )
    return out


def validate_template(template: Template) -> None:
    """Raise LanguageError naming the template id for anything a generator could not fill."""
    where = f"template {template.id!r}"
    if template.instruction_class not in INSTRUCTION_CLASSES:
        raise LanguageError(f"{where}: unknown class {template.instruction_class!r}")
    if template.split not in SPLITS:
        raise LanguageError(f"{where}: split must be one of {SPLITS}, got {template.split!r}")
    if template.style not in STYLES:
        raise LanguageError(f"{where}: style must be one of {STYLES}, got {template.style!r}")
    if template.instruction_class == "instruction-not-supported" and template.kind not in NEGATIVE_KINDS:
        raise LanguageError(f"{where}: negative kind must be one of {NEGATIVE_KINDS}, got {template.kind!r}")
    unknown = sorted(template.placeholders - PLACEHOLDERS)
    if unknown:
        raise LanguageError(
            f"{where}: unknown placeholder {{{unknown[0]}}} (known: {', '.join(sorted(PLACEHOLDERS))})"
        )
    missing = REQUIRED[template.instruction_class] - template.placeholders
    if missing:
        raise LanguageError(f"{where}: a {template.instruction_class} template needs {sorted(missing)}")


def fill(
    template: Template, values: Mapping[str, str], *, prefix: str = "", suffix: str = ""
) -> FilledTemplate:
    """Fill `prefix + template.text + suffix`; spans of each placeholder are char offsets, end exclusive."""
    pattern = prefix + template.text + suffix
    parts: list[str] = []
    slots: dict[str, list[tuple[int, int]]] = {}
    cursor = 0
    length = 0
    for match in _PLACEHOLDER_RE.finditer(pattern):
        key = match.group(1)
        if key not in PLACEHOLDERS:
            raise LanguageError(f"template {template.id!r}: unknown placeholder {{{key}}}")
        if key not in values:
            raise LanguageError(f"template {template.id!r}: no value given for placeholder {{{key}}}")
        literal = pattern[cursor : match.start()]
        parts.append(literal)
        length += len(literal)
        value = values[key]
        slots.setdefault(key, []).append((length, length + len(value)))
        parts.append(value)
        length += len(value)
        cursor = match.end()
    parts.append(pattern[cursor:])
    return FilledTemplate(text="".join(parts), slots={k: tuple(v) for k, v in slots.items()})
