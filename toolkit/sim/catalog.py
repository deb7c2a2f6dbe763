"""The object catalog: typed records loaded from `catalog.toml`.

An object's referring expressions are composed here from its attributes,
from the most detailed ("the black and red soy sauce bottle with the red
cap") to the simplest ("it"). Every expression carries the attributes it
uses, as `(key, value)` pairs, so that the language stage can test which
objects of a scene an expression fits (`CatalogObject.satisfies`) and pick
the least detailed one that is unique.
"""

from __future__ import annotations

import tomllib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

from toolkit.errors import CatalogError, UnknownObjectError

# Attribute keys an expression may use. "hypernym" covers broader words
# ("toy", "fruit"), "part" a visible part ("red cap").
ATTRIBUTE_KEYS = (
    "category",
    "kind",
    "hypernym",
    "color",
    "material",
    "size",
    "part",
    "content",
    "animal",
)

Tag = tuple[str, str]


@dataclass(frozen=True)
class Expression:
    """A referring expression and the attributes it relies on.

    `detail` is the number of attributes: 0 for "it", higher is more specific.
    """

    text: str
    attributes: tuple[Tag, ...]

    @property
    def detail(self) -> int:
        return len(self.attributes)


@dataclass(frozen=True)
class CatalogObject:
    """One household-like object: identity, appearance, affordances, language.

    Where other objects can rest on it is not stated here: its shape builder
    derives it (`toolkit.sim.support.SupportTable`).
    """

    id: str
    kind: str
    category: str
    hypernyms: tuple[str, ...]
    colors: tuple[str, ...]
    material: str
    size: str
    parts: tuple[str, ...]
    shape: Mapping[str, Any]
    graspable: bool
    content: str = ""
    animal: str = ""
    extra: tuple[Expression, ...] = ()
    expressions: tuple[Expression, ...] = field(default=(), compare=False)

    def values(self, key: str) -> frozenset[str]:
        """Every value this object has for an attribute key (colours in words)."""
        table: dict[str, tuple[str, ...]] = {
            "category": (self.category,),
            "kind": (self.kind,),
            "hypernym": self.hypernyms,
            "color": tuple(color_word(c) for c in self.colors),
            "material": (self.material,),
            "size": (self.size,),
            "part": self.parts,
            "content": (self.content,) if self.content else (),
            "animal": (self.animal,) if self.animal else (),
        }
        if key not in table:
            raise CatalogError(f"unknown attribute key {key!r}; known: {', '.join(ATTRIBUTE_KEYS)}")
        return frozenset(table[key])

    def satisfies(self, expression: Expression) -> bool:
        """True when every attribute the expression uses is true of this object."""
        return all(value in self.values(key) for key, value in expression.attributes)

    @property
    def main_color(self) -> str:
        return color_word(self.colors[0])


def color_word(color: str) -> str:
    """Catalog colour keys use underscores; language uses spaces."""
    return color.replace("_", " ")


@dataclass(frozen=True)
class Catalog:
    """The whole catalog: objects by id, and the named colours (RGB in [0, 1])."""

    objects: Mapping[str, CatalogObject]
    colors: Mapping[str, tuple[float, float, float]]

    def __getitem__(self, object_id: str) -> CatalogObject:
        try:
            return self.objects[object_id]
        except KeyError:
            raise UnknownObjectError(object_id, list(self.objects)) from None

    def __iter__(self) -> Iterator[CatalogObject]:
        return iter(self.objects.values())

    def __len__(self) -> int:
        return len(self.objects)

    @property
    def ids(self) -> tuple[str, ...]:
        return tuple(self.objects)

    def rgb(self, color: str) -> tuple[float, float, float]:
        try:
            return self.colors[color]
        except KeyError:
            raise CatalogError(f"colour {color!r} is not in the catalog's [colors] table") from None


@cache
def default_catalog() -> Catalog:
    """The catalog shipped with the toolkit (loaded once; it is immutable)."""
    text = resources.files("toolkit.sim").joinpath("catalog.toml").read_text(encoding="utf-8")
    return parse_catalog(text)


def load_catalog(path: Path) -> Catalog:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise CatalogError(f"cannot read catalog {path}: {exc}") from exc
    return parse_catalog(text)


def parse_catalog(text: str) -> Catalog:
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CatalogError(f"catalog is not valid TOML: {exc}") from exc
    colors = {name: _rgb(name, value) for name, value in raw.get("colors", {}).items()}
    objects: dict[str, CatalogObject] = {}
    for entry in raw.get("object", []):
        obj = _parse_object(entry, colors)
        if obj.id in objects:
            raise CatalogError(f"object id {obj.id!r} appears twice in the catalog")
        objects[obj.id] = obj
    if not objects:
        raise CatalogError("catalog has no [[object]] entries")
    return Catalog(objects=objects, colors=colors)


def _rgb(name: str, value: Any) -> tuple[float, float, float]:
    if not (isinstance(value, list) and len(value) == 3):
        raise CatalogError(f"colour {name!r} must be [r, g, b] in [0, 1], got {value!r}")
    r, g, b = (float(v) for v in value)
    return (r, g, b)


def _parse_object(entry: Mapping[str, Any], colors: Mapping[str, Any]) -> CatalogObject:
    object_id = entry.get("id", "<missing id>")
    try:
        obj = CatalogObject(
            id=str(entry["id"]),
            kind=str(entry["kind"]),
            category=str(entry["category"]),
            hypernyms=tuple(entry.get("hypernyms", ())),
            colors=tuple(entry["colors"]),
            material=str(entry["material"]),
            size=str(entry["size"]),
            parts=tuple(entry.get("parts", ())),
            shape=dict(entry["shape"]),
            graspable=bool(entry["graspable"]),
            content=str(entry.get("content", "")),
            animal=str(entry.get("animal", "")),
            extra=tuple(_parse_extra(e) for e in entry.get("extra", ())),
        )
    except KeyError as exc:
        raise CatalogError(f"object {object_id!r} lacks field {exc.args[0]!r}") from None
    if "receptacle" in entry:
        raise CatalogError(
            f"object {object_id!r}: `receptacle` is derived from the shape (toolkit.sim.support); remove it"
        )
    unknown = [c for c in obj.colors if c not in colors]
    if unknown:
        raise CatalogError(f"object {obj.id!r} uses colours not in [colors]: {unknown}")
    expressions = compose_expressions(obj)
    return CatalogObject(**{**obj.__dict__, "expressions": expressions})


def _parse_extra(entry: Mapping[str, Any]) -> Expression:
    tags: list[Tag] = []
    for item in entry["attributes"]:
        key, _, value = str(item).partition("=")
        if key not in ATTRIBUTE_KEYS or not value:
            raise CatalogError(f"extra expression attribute {item!r} is not key=value")
        tags.append((key, value))
    return Expression(text=str(entry["text"]), attributes=tuple(tags))


def compose_expressions(obj: CatalogObject) -> tuple[Expression, ...]:
    """All referring expressions of an object, most detailed first, deduplicated.

    Every composed expression is true of the object by construction; the
    attributes it names are exactly those it relies on.
    """
    colors = [color_word(c) for c in obj.colors]
    main = colors[0]
    noun_phrases: list[tuple[str, tuple[Tag, ...]]] = [
        (obj.category, (("category", obj.category),)),
        (obj.kind, (("kind", obj.kind),)),
        *((h, (("hypernym", h),)) for h in obj.hypernyms),
    ]
    found: list[Expression] = [Expression("it", ()), Expression("the object", ())]
    for noun, tags in noun_phrases:
        found.append(Expression(f"the {noun}", tags))
        found.append(Expression(f"the {main} {noun}", (("color", main), *tags)))
    cat = (("category", obj.category),)
    kind = (("kind", obj.kind),)
    # Size is relative to the category ("the small bottle"); "the medium toy" says little.
    found.append(Expression(f"the {obj.size} {obj.category}", (("size", obj.size), *cat)))
    found.append(Expression(f"the {obj.material} {obj.category}", (("material", obj.material), *cat)))
    found.append(Expression(f"the {obj.material} {obj.kind}", (("material", obj.material), *kind)))
    found.append(Expression(f"the {main} one", (("color", main),)))
    found.append(
        Expression(f"the {obj.size} {main} {obj.category}", (("size", obj.size), ("color", main), *cat))
    )
    if len(colors) > 1:
        pair = (("color", colors[0]), ("color", colors[1]))
        found.append(Expression(f"the {colors[0]} and {colors[1]} {obj.category}", (*pair, *cat)))
        found.append(Expression(f"the {colors[0]} and {colors[1]} {obj.kind}", (*pair, *kind)))
        found.append(Expression(f"the {colors[1]} {obj.category}", (("color", colors[1]), *cat)))
    for part in obj.parts:
        found.append(Expression(f"the {obj.category} with the {part}", (("part", part), *cat)))
        found.append(Expression(f"the {obj.kind} with the {part}", (("part", part), *kind)))
    if obj.content:
        content = (("content", obj.content),)
        found.append(Expression(f"the {obj.category} of {obj.content}", (*content, *cat)))
        found.append(Expression(f"the {obj.content}", content))
    if obj.animal and obj.animal != obj.category:
        found.append(Expression(f"the {obj.animal}", (("animal", obj.animal),)))
    found.extend(obj.extra)
    unique = {e.text: e for e in found}
    return tuple(sorted(unique.values(), key=lambda e: (-e.detail, e.text)))
