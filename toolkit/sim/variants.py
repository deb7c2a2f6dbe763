"""Catalog variants: look-alikes a home has, as catalog objects of their own.

- `colourway`: the same product in another colourway. Same shape template
  and parameters; every colour the shape uses is replaced by another colour
  of the palette that is clearly different (RGB distance >= COLOURWAY_MIN_DISTANCE).
- `same_shape`: two mugs of one shape. Same shape; only the body colour
  changes, to a nearby colour of the palette (distance within
  SAME_SHAPE_DISTANCE), while caps, handles, labels keep theirs.

A variant gets its own id (`<base id>@<kind>-<k>`) and referring
expressions composed from its new colours, and `with_variants` gives a
catalog that also holds it, so scenes, rendering, proposals and the judge
treat it like any other object; the default catalog is never changed.
The choice of colours is a deterministic function of (base id, kind, k).
"""

from __future__ import annotations

import dataclasses
import zlib
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from toolkit.errors import CatalogError
from toolkit.sim.catalog import Catalog, CatalogObject, color_word, compose_expressions

VARIANT_KINDS = ("colourway", "same_shape")
COLOURWAY_MIN_DISTANCE = 0.35
SAME_SHAPE_DISTANCE = (0.15, 0.55)
# "clear" is glass, not paint: only a glass keeps it, nothing else is recoloured to it.
GLASS = "clear"


def variant_id(base_id: str, kind: str, k: int) -> str:
    return f"{base_id}@{kind}-{k}"


def shape_colours(obj: CatalogObject, catalog: Catalog) -> tuple[str, ...]:
    """The palette colours the object's shape uses (body first), without repeats."""
    keys = [str(obj.shape["body"])] if "body" in obj.shape else []
    keys += [str(v) for k, v in obj.shape.items() if k != "body" and isinstance(v, str)]
    return tuple(dict.fromkeys(k for k in keys if k in catalog.colors))


def make_variant(obj: CatalogObject, catalog: Catalog, kind: str, k: int) -> CatalogObject:
    """Variant `k` of `kind` of `obj` (see the module docstring); CatalogError when the palette has none."""
    rng = np.random.default_rng(zlib.crc32(variant_id(obj.id, kind, k).encode()))
    colours = shape_colours(obj, catalog)
    if not colours:
        raise CatalogError(f"object {obj.id!r} has no palette colour in its shape: it has no {kind}")
    if kind == "colourway":
        mapping = _colourway(colours, catalog, rng)
    elif kind == "same_shape":
        mapping = {colours[0]: _near(colours[0], catalog, rng, exclude=set(colours))}
    else:
        raise CatalogError(f"unknown variant kind {kind!r}; known: {', '.join(VARIANT_KINDS)}")
    return recoloured(obj, mapping, new_id=variant_id(obj.id, kind, k))


def recoloured(obj: CatalogObject, mapping: Mapping[str, str], *, new_id: str) -> CatalogObject:
    """`obj` with its shape's colours (and its colour words) replaced by `mapping`, under `new_id`."""
    shape: dict[str, Any] = {
        key: mapping.get(value, value) if isinstance(value, str) else value
        for key, value in obj.shape.items()
    }
    colors = tuple(dict.fromkeys(mapping.get(c, c) for c in obj.colors))
    parts = tuple(_recoloured_part(p, mapping) for p in obj.parts)
    made = dataclasses.replace(obj, id=new_id, colors=colors, parts=parts, shape=shape, expressions=())
    return dataclasses.replace(made, expressions=compose_expressions(made))


def _recoloured_part(part: str, mapping: Mapping[str, str]) -> str:
    """ "red cap" -> "orange cap" when red became orange (parts are named "<colour> <part>")."""
    for old, new in mapping.items():
        word = color_word(old)
        if part.startswith(word + " "):
            return color_word(new) + part[len(word) :]
    return part


def with_variants(catalog: Catalog, variants: Iterable[CatalogObject]) -> Catalog:
    """A catalog holding `catalog`'s objects and the variants (CatalogError on a clashing id)."""
    objects = dict(catalog.objects)
    for variant in variants:
        if variant.id in objects:
            raise CatalogError(f"variant id {variant.id!r} is already in the catalog")
        objects[variant.id] = variant
    return Catalog(objects=objects, colors=catalog.colors)


def _distance(catalog: Catalog, a: str, b: str) -> float:
    return float(np.linalg.norm(np.subtract(catalog.rgb(a), catalog.rgb(b))))


def _colourway(colours: tuple[str, ...], catalog: Catalog, rng: np.random.Generator) -> dict[str, str]:
    """Each colour to a distinct, clearly different palette colour."""
    mapping: dict[str, str] = {}
    for colour in colours:
        taken = set(colours) | set(mapping.values()) | {GLASS}
        far = [
            c
            for c in catalog.colors
            if c not in taken and _distance(catalog, c, colour) >= COLOURWAY_MIN_DISTANCE
        ]
        if not far:
            raise CatalogError(f"the palette has no colour far enough from {colour!r} for a colourway")
        mapping[colour] = far[int(rng.integers(len(far)))]
    return mapping


def _near(colour: str, catalog: Catalog, rng: np.random.Generator, *, exclude: set[str]) -> str:
    low, high = SAME_SHAPE_DISTANCE
    free = [c for c in catalog.colors if c not in exclude | {GLASS}]
    near = [c for c in free if low <= _distance(catalog, c, colour) <= high]
    if not near:
        # Few colours sit near the extremes of the palette: the nearest one that is not too close.
        near = sorted(
            (c for c in free if _distance(catalog, c, colour) >= low),
            key=lambda c: _distance(catalog, c, colour),
        )[:1]
    if not near:
        raise CatalogError(f"the palette has no colour near {colour!r}")
    return near[int(rng.integers(len(near)))]
