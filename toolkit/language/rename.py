"""Replace referring expressions by names, as the paper builds its "w/ naming" instructions.

"Put the red cup on the tray" with {2: "Maru chan"} (the cup is object 2)
becomes "Put Maru chan on the tray": the span is retyped `name`, keeps its
object, and every later offset moves. A memorised name identifies its
object, so a renamed span is unambiguous and the instruction's label is
recomputed from the spans that remain.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Mapping

from toolkit.errors import LanguageError
from toolkit.language.ambiguity import combine_labels
from toolkit.language.records import EntitySpan, Instruction

RENAMABLE = ("src", "dst")


def rename(instruction: Instruction, names: Mapping[int, str]) -> Instruction:
    """A copy of a pick-and-place instruction with the src/dst spans of `names`' objects replaced.

    Raises LanguageError for an empty name or a name no span can take.
    """
    for index, name in names.items():
        if not name.strip():
            raise LanguageError(f"empty name for object {index}")
    targets = {
        i for i, s in enumerate(instruction.spans) if s.entity_type in RENAMABLE and s.object_index in names
    }
    missing = set(names) - {instruction.spans[i].object_index for i in targets}
    if missing:
        raise LanguageError(
            f"instruction {instruction.text!r} has no src/dst span for objects {sorted(missing)}"
        )
    order = sorted(range(len(instruction.spans)), key=lambda i: instruction.spans[i].start)
    _check_disjoint(instruction, order)
    text, spans = _rebuild(instruction, order, targets, names)
    refs = list(instruction.meta.get("references", [None] * len(spans)))
    labels = list(instruction.meta.get("span_labels", ["unambiguous"] * len(spans)))
    for i in targets:
        refs[i] = None
        labels[i] = "unambiguous"
    used = {
        **{str(k): v for k, v in instruction.meta.get("names", {}).items()},
        **{str(k): v for k, v in names.items()},
    }
    first = next(
        (
            names[s.object_index]
            for s in sorted(spans, key=lambda s: s.start)
            if s.entity_type == "name" and s.object_index is not None and s.object_index in names
        ),
        instruction.name,
    )
    meta = {
        **instruction.meta,
        "references": refs,
        "span_labels": labels,
        "names": used,
        "renamed_from": instruction.text,
    }
    return dataclasses.replace(
        instruction, text=text, spans=tuple(spans), name=first, ambiguity=combine_labels(labels), meta=meta
    )


def _check_disjoint(instruction: Instruction, order: list[int]) -> None:
    for a, b in itertools.pairwise(order):
        if instruction.spans[a].end > instruction.spans[b].start:
            raise LanguageError(f"instruction {instruction.text!r} has overlapping spans; cannot rename")


def _rebuild(
    instruction: Instruction, order: list[int], targets: set[int], names: Mapping[int, str]
) -> tuple[str, list[EntitySpan]]:
    pieces: list[str] = []
    spans: list[EntitySpan | None] = [None] * len(instruction.spans)
    cursor = 0
    shift = 0
    for i in order:
        span = instruction.spans[i]
        pieces.append(instruction.text[cursor : span.start])
        if i in targets:
            assert span.object_index is not None
            name = names[span.object_index]
            pieces.append(name)
            spans[i] = EntitySpan(
                span.start + shift,
                span.start + shift + len(name),
                "name",
                span.object_index,
                (span.object_index,),
            )
            shift += len(name) - (span.end - span.start)
        else:
            pieces.append(instruction.text[span.start : span.end])
            spans[i] = dataclasses.replace(span, start=span.start + shift, end=span.end + shift)
        cursor = span.end
    pieces.append(instruction.text[cursor:])
    return "".join(pieces), [s for s in spans if s is not None]
