"""Referring expressions: which objects a phrase fits, and the least detailed unique one.

A `Reference` is a catalog `Expression` (attributes only: "the red cup"),
optionally narrowed by a spatial relation seen from the viewer ("the cup on
the left", "the cup left of the tray"). The objects a reference fits are
computed from the catalog's attributes and the scene layout only; every
object on the table counts, visible or not.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from toolkit.errors import LanguageError
from toolkit.language.context import SceneContext
from toolkit.language.spatial import (
    BINARY,
    RELATIONS,
    SUPERLATIVES,
    holds,
    related_candidates,
    superlative_candidates,
    viewer_positions,
)
from toolkit.sim.catalog import ATTRIBUTE_KEYS, Catalog, CatalogObject, Expression, color_word

_SUPERLATIVE_PAIR = {
    "leftmost": "on the left",
    "rightmost": "on the right",
    "frontmost": "in front",
    "backmost": "at the back",
}
_SUPERLATIVE_MANY = {
    "leftmost": ("the leftmost {noun}", "{base} on the far left"),
    "rightmost": ("the rightmost {noun}", "{base} on the far right"),
    "frontmost": ("the nearest {noun}", "{base} closest to me", "{base} at the front"),
    "backmost": ("the farthest {noun}", "{base} farthest from me", "{base} at the very back"),
}
_BINARY_PHRASES = {
    "left_of": ("{base} left of {lm}", "{base} to the left of {lm}", "{base} on the left of {lm}"),
    "right_of": ("{base} right of {lm}", "{base} to the right of {lm}", "{base} on the right of {lm}"),
    "in_front_of": ("{base} in front of {lm}",),
    "behind": ("{base} behind {lm}", "{base} at the back of {lm}"),
    "next_to": ("{base} next to {lm}", "{base} beside {lm}", "{base} near {lm}"),
}


@dataclass(frozen=True)
class Reference:
    """A referring phrase: attributes (`base`), optionally a spatial relation and its landmark.

    `text` is the canonical phrase (with "the"); `landmark` is the instance
    index of the landmark object for binary relations.
    """

    text: str
    base: Expression
    relation: str = ""
    landmark: int | None = None

    @property
    def detail(self) -> int:
        return self.base.detail + (1 if self.relation else 0)

    def to_dict(self) -> dict[str, Any]:
        return {
            "text": self.text,
            "attributes": [list(a) for a in self.base.attributes],
            "base_text": self.base.text,
            "relation": self.relation,
            "landmark": self.landmark,
        }

    @classmethod
    def from_dict(cls, raw: dict[str, Any]) -> Reference:
        attributes = tuple((str(k), str(v)) for k, v in raw["attributes"])
        for key, _ in attributes:
            if key not in ATTRIBUTE_KEYS:
                raise LanguageError(f"reference {raw.get('text')!r} uses unknown attribute key {key!r}")
        relation = str(raw.get("relation", ""))
        if relation and relation not in RELATIONS:
            raise LanguageError(f"reference {raw.get('text')!r} uses unknown relation {relation!r}")
        landmark = raw.get("landmark")
        return cls(
            text=str(raw["text"]),
            base=Expression(str(raw.get("base_text", raw["text"])), attributes),
            relation=relation,
            landmark=None if landmark is None else int(landmark),
        )


def plain(expression: Expression) -> Reference:
    return Reference(text=expression.text, base=expression)


def usable_expressions(obj: CatalogObject) -> tuple[Expression, ...]:
    """The object's catalog expressions, minus composed oddities ("the plastic plastic cup")."""
    return tuple(e for e in obj.expressions if not _repeats_a_word(e.text))


def _repeats_a_word(text: str) -> bool:
    words = text.split()
    return any(a == b for a, b in itertools.pairwise(words))


def fitting(expression: Expression, context: SceneContext, catalog: Catalog) -> tuple[int, ...]:
    """Instance indices of the scene objects the attribute expression is true of."""
    return tuple(o.index for o in context.objects if satisfies(catalog[o.catalog_id], expression))


def satisfies(obj: CatalogObject, expression: Expression) -> bool:
    """Same answer as `CatalogObject.satisfies`, reading only the attributes the expression uses.

    The generator asks this hundreds of thousands of times per dataset, and
    `CatalogObject.values` builds every attribute's values on each call.
    """
    for key, value in expression.attributes:
        if key == "color":
            if not any(color_word(c) == value for c in obj.colors):
                return False
        elif key == "hypernym":
            if value not in obj.hypernyms:
                return False
        elif key == "part":
            if value not in obj.parts:
                return False
        elif key in _SCALAR_KEYS:
            if getattr(obj, key) != value or not value:
                return False
        elif value not in obj.values(key):
            return False
    return True


_SCALAR_KEYS = frozenset({"category", "kind", "material", "size", "content", "animal"})


def candidates(reference: Reference | Expression, context: SceneContext, catalog: Catalog) -> tuple[int, ...]:
    """Instance indices of the scene objects a reference fits (attributes, then the relation)."""
    ref = plain(reference) if isinstance(reference, Expression) else reference
    group = fitting(ref.base, context, catalog)
    if not ref.relation:
        return group
    positions = viewer_positions(context)
    if ref.relation in SUPERLATIVES:
        return superlative_candidates(group, ref.relation, positions)
    if ref.landmark is None or ref.landmark not in positions:
        raise LanguageError(
            f"reference {ref.text!r}: relation {ref.relation!r} needs a landmark in the scene"
        )
    return related_candidates(group, ref.landmark, ref.relation, positions)


def unique_expressions(target: int, context: SceneContext, catalog: Catalog) -> tuple[Expression, ...]:
    """Attribute-only expressions of the target that fit it alone, least detailed first."""
    obj = catalog[context.object(target).catalog_id]
    unique = [e for e in usable_expressions(obj) if fitting(e, context, catalog) == (target,)]
    return tuple(sorted(unique, key=lambda e: (e.detail, e.text)))


def least_detailed_unique(target: int, context: SceneContext, catalog: Catalog) -> tuple[Expression, ...]:
    """Every unique attribute-only expression of the target at the lowest detail level (empty if none)."""
    unique = unique_expressions(target, context, catalog)
    if not unique:
        return ()
    lowest = unique[0].detail
    return tuple(e for e in unique if e.detail == lowest)


def spatial_references(
    target: int, context: SceneContext, catalog: Catalog, rng: np.random.Generator, *, max_detail: int
) -> list[Reference]:
    """Unique references of the target that use a spatial relation on a base of at most `max_detail`.

    Bases are attribute expressions that fit the target and at least one
    other object (so the relation does the disambiguating). Landmarks of
    binary relations are other objects, referred to by their least detailed
    unique expression.
    """
    obj = catalog[context.object(target).catalog_id]
    bases = [
        e
        for e in usable_expressions(obj)
        if e.text != "it" and e.detail <= max_detail and len(fitting(e, context, catalog)) >= 2
    ]
    positions = viewer_positions(context)
    landmarks = _landmark_phrases(target, context, catalog, rng)
    found: list[Reference] = []
    for base in bases:
        group = fitting(base, context, catalog)
        for relation in SUPERLATIVES:
            if superlative_candidates(group, relation, positions) == (target,):
                found.append(Reference(_superlative_text(base, relation, len(group), rng), base, relation))
        for landmark, lm_text in landmarks.items():
            for relation in BINARY:
                strict = holds(positions[target], positions[landmark], relation, strict=True)
                if strict and related_candidates(group, landmark, relation, positions) == (target,):
                    text = _pick(rng, _BINARY_PHRASES[relation]).format(base=base.text, lm=lm_text)
                    found.append(Reference(text, base, relation, landmark))
    return found


def _landmark_phrases(
    target: int, context: SceneContext, catalog: Catalog, rng: np.random.Generator
) -> dict[int, str]:
    out = {}
    for obj in context.objects:
        if obj.index == target:
            continue
        options = least_detailed_unique(obj.index, context, catalog)
        if options and options[0].detail > 0:
            out[obj.index] = _pick(rng, [e.text for e in options])
    return out


def _superlative_text(base: Expression, relation: str, group_size: int, rng: np.random.Generator) -> str:
    if group_size == 2:
        return f"{base.text} {_SUPERLATIVE_PAIR[relation]}"
    noun = base.text.removeprefix("the ")
    return _pick(rng, _SUPERLATIVE_MANY[relation]).format(base=base.text, noun=noun)


def _pick(rng: np.random.Generator, options: Sequence[str]) -> str:
    return options[int(rng.integers(len(options)))]


def choose_reference(
    target: int,
    context: SceneContext,
    catalog: Catalog,
    rng: np.random.Generator,
    *,
    spatial_rate: float = 0.0,
    overspecify_rate: float = 0.0,
) -> Reference:
    """A unique reference of the target: the least detailed attribute-only one by default.

    With probability `spatial_rate` (or when no attribute-only expression is
    unique) a spatial reference is used; with `overspecify_rate` the next
    detail level up. Raises LanguageError when nothing identifies the target.
    """
    unique = unique_expressions(target, context, catalog)
    lowest = unique[0].detail if unique else 99
    if not unique or rng.random() < spatial_rate:
        spatial = spatial_references(target, context, catalog, rng, max_detail=max(lowest, 1))
        if spatial:
            return spatial[int(rng.integers(len(spatial)))]
    if not unique:
        raise LanguageError(
            f"no expression identifies object {target} ({context.object(target).catalog_id}) uniquely "
            f"in scene {context.scene_id!r}"
        )
    level = lowest
    if rng.random() < overspecify_rate and any(e.detail > lowest for e in unique):
        level = min(e.detail for e in unique if e.detail > lowest)
    options = [e for e in unique if e.detail == level]
    weights = np.array([_naturalness(e) for e in options])
    return plain(options[int(rng.choice(len(options), p=weights / weights.sum()))])


# People name the category first ("the bowl"), broader words ("the tableware") less often.
_KEY_WEIGHT = {
    "category": 4.0,
    "kind": 3.0,
    "animal": 2.0,
    "color": 1.5,
    "part": 1.0,
    "material": 1.0,
    "size": 1.0,
    "content": 0.7,
    "hypernym": 0.7,
}


def _naturalness(expression: Expression) -> float:
    """A sampling weight among equally detailed expressions (higher: more natural)."""
    if not expression.attributes:
        return 1.0
    return float(np.prod([_KEY_WEIGHT.get(key, 1.0) for key, _ in expression.attributes]))
