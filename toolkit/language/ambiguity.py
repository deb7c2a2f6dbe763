"""Ambiguity labels, computed from the scene and the catalog (the paper, Sec. IV-A).

- `multiple_candidates`: the phrase fits two or more objects of the scene.
- `incorrect_reference`: the phrase is false of the intended target (wrong
  category or attribute, e.g. "the shiba dog" for a cat figure).
- `unambiguous`: the phrase fits the target and nothing else.

An instruction's label is the worst of its spans' labels, incorrect_reference
first: a wrong description misleads even when another span is fine. A name
span is unambiguous (a memorised name identifies its object).
Instruction-not-supported instructions are labelled `unambiguous`: the labels
describe how well a supported instruction identifies its target, and those
instructions have no target to identify.

Generating ambiguity on purpose (`ambiguous_reference`) picks a phrase whose
computed label is the wanted one; the label itself is never assigned.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Sequence

import numpy as np

from toolkit.errors import LanguageError
from toolkit.language.context import SceneContext
from toolkit.language.records import AMBIGUITY_LABELS, Instruction
from toolkit.language.references import Reference, candidates, fitting, plain, usable_expressions
from toolkit.sim.catalog import Catalog, CatalogObject, Expression, default_catalog

AMBIGUOUS_LABELS = ("multiple_candidates", "incorrect_reference")
# Wrong on these keys means wrong category or attribute; size alone is relative, not a clean error.
_DESCRIPTIVE_KEYS = frozenset(
    {"category", "kind", "animal", "content", "color", "hypernym", "part", "material"}
)
_SEVERITY = {"unambiguous": 0, "multiple_candidates": 1, "incorrect_reference": 2}


def label_reference(
    expression: Expression | Reference,
    target_index: int,
    context: SceneContext,
    *,
    catalog: Catalog | None = None,
) -> tuple[str, tuple[int, ...]]:
    """The ambiguity label of a phrase meant for `target_index`, and the objects it fits."""
    fits = candidates(expression, context, catalog or default_catalog())
    if target_index not in fits:
        return "incorrect_reference", fits
    if len(fits) >= 2:
        return "multiple_candidates", fits
    return "unambiguous", fits


def combine_labels(labels: Iterable[str]) -> str:
    """An instruction's label from its spans' labels (the most severe one)."""
    worst = "unambiguous"
    for label in labels:
        if label not in _SEVERITY:
            raise LanguageError(f"unknown ambiguity label {label!r}; known: {AMBIGUITY_LABELS}")
        worst = label if _SEVERITY[label] > _SEVERITY[worst] else worst
    return worst


def ambiguous_reference(
    kind: str,
    target: int,
    context: SceneContext,
    catalog: Catalog,
    rng: np.random.Generator,
    *,
    avoid: Sequence[int] = (),
) -> Reference | None:
    """A phrase for `target` whose computed label is `kind`, or None when the scene allows none.

    `avoid` are objects the instruction names otherwise (the dst of a src):
    the phrase must point somewhere besides them, so that "put the cup in
    the cup" cannot come out.
    """
    if kind == "multiple_candidates":
        return _multiple_candidates(target, context, catalog, rng, set(avoid))
    if kind == "incorrect_reference":
        return _incorrect(target, context, catalog, rng, set(avoid))
    raise LanguageError(f"ambiguity kind must be one of {AMBIGUOUS_LABELS}, got {kind!r}")


def _multiple_candidates(
    target: int, context: SceneContext, catalog: Catalog, rng: np.random.Generator, avoid: set[int]
) -> Reference | None:
    obj = catalog[context.object(target).catalog_id]
    shared = [
        e for e in usable_expressions(obj) if len(set(fitting(e, context, catalog)) - avoid - {target}) >= 1
    ]
    # Prefer real descriptions ("the bottle") over "the object" / "it".
    described = [e for e in shared if e.detail >= 1]
    pool = described or shared
    if not pool:
        return None
    return plain(pool[int(rng.integers(len(pool)))])


def _incorrect(
    target: int, context: SceneContext, catalog: Catalog, rng: np.random.Generator, avoid: set[int]
) -> Reference | None:
    """A phrase of a similar object (same category or hypernym) that is false of the target.

    Clean cases first: phrases that fit no scene object; else ones that fit
    exactly one other object (the speaker confused the two).
    """
    obj = catalog[context.object(target).catalog_id]
    for pool_objects in _similarity_tiers(obj, catalog):
        wrong = [e for o in pool_objects for e in usable_expressions(o) if _wrong_for(e, obj)]
        wrong = list({e.text: e for e in wrong}.values())
        for allowed in (0, 1):
            pool = [
                e
                for e in wrong
                if len(fitting(e, context, catalog)) == allowed
                and not set(fitting(e, context, catalog)) & avoid
            ]
            if pool:
                return plain(pool[int(rng.integers(len(pool)))])
    return None


def _similarity_tiers(obj: CatalogObject, catalog: Catalog) -> list[list[CatalogObject]]:
    """Other catalog objects from most to least similar: same category, then most hypernyms shared."""
    others = [o for o in catalog if o.id != obj.id]
    same = [o for o in others if o.category == obj.category]
    rest = [o for o in others if o.category != obj.category]
    overlap = {o.id: len(set(o.hypernyms) & set(obj.hypernyms)) for o in rest}
    tiers = [same]
    for shared in sorted({v for v in overlap.values() if v > 0}, reverse=True):
        tiers.append([o for o in rest if overlap[o.id] == shared])
    tiers.append([o for o in rest if overlap[o.id] == 0])
    return [t for t in tiers if t]


def _wrong_for(expression: Expression, obj: CatalogObject) -> bool:
    failing = {key for key, value in expression.attributes if value not in obj.values(key)}
    return bool(failing & _DESCRIPTIVE_KEYS)


def relabel(
    instruction: Instruction, context: SceneContext, *, catalog: Catalog | None = None
) -> Instruction:
    """Recompute span candidates and the instruction's label from the references in `meta`.

    `meta["references"]` holds, per span, the reference dict the generator
    used (None for names and untyped phrases).
    """
    catalog = catalog or default_catalog()
    refs = instruction.meta.get("references", [None] * len(instruction.spans))
    if len(refs) != len(instruction.spans):
        raise LanguageError(f"instruction {instruction.text!r}: meta references do not match its spans")
    spans, labels = [], []
    for span, raw in zip(instruction.spans, refs, strict=True):
        if raw is None or span.object_index is None:
            spans.append(span)
            labels.append("unambiguous")
            continue
        label, fits = label_reference(Reference.from_dict(raw), span.object_index, context, catalog=catalog)
        spans.append(dataclasses.replace(span, candidates=fits))
        labels.append(label)
    supported = instruction.instruction_class != "instruction-not-supported"
    meta = {**instruction.meta, "span_labels": labels}
    return dataclasses.replace(
        instruction,
        spans=tuple(spans),
        meta=meta,
        ambiguity=combine_labels(labels) if supported else "unambiguous",
    )
