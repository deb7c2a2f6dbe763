"""Typed records of generated (or imported) instructions.

Spans are Python character offsets `[start, end)` into `Instruction.text`.
Object references are scene instance indices (see toolkit.sim.world: instance
k is segmentation label k + 1).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

ENTITY_TYPES = ("name", "object_to_be_named", "src", "dst")
INSTRUCTION_CLASSES = ("naming-object", "pick-and-place", "instruction-not-supported")
AMBIGUITY_LABELS = ("unambiguous", "multiple_candidates", "incorrect_reference")
# Where a pick-and-place source would rest on its destination (`toolkit.sim.support`): in a
# container, on a carrier, on a top; "awkward" where it does not fit (the stress share); "" when
# not known (not pick-and-place, imported, or made before this field existed).
PLACEMENTS = ("in", "on", "top", "awkward")


@dataclass(frozen=True)
class EntitySpan:
    """A typed phrase of an instruction and the object it refers to.

    `object_index` is the intended object (None for a name span that has no
    box of its own); `candidates` are the scene objects the phrase fits.
    """

    start: int
    end: int
    entity_type: str
    object_index: int | None
    candidates: tuple[int, ...] = ()

    def text_in(self, instruction: str) -> str:
        return instruction[self.start : self.end]

    def to_dict(self) -> dict[str, Any]:
        return {
            "start": self.start,
            "end": self.end,
            "entity_type": self.entity_type,
            "object_index": self.object_index,
            "candidates": list(self.candidates),
        }

    @classmethod
    def from_dict(cls, raw: dict[str, Any]) -> EntitySpan:
        index = raw.get("object_index")
        return cls(
            start=int(raw["start"]),
            end=int(raw["end"]),
            entity_type=str(raw["entity_type"]),
            object_index=None if index is None else int(index),
            candidates=tuple(int(c) for c in raw.get("candidates", ())),
        )


@dataclass(frozen=True)
class Instruction:
    """One instruction about one scene, seen from one view.

    `src_index`/`dst_index` are the intended pick and place objects
    (pick-and-place); `named_index` the object being named (naming-object).
    `name` is the name the instruction gives or uses, if any. `ambiguity`
    is computed from the scene and the catalog, never assigned at random.
    `placement` (pick-and-place): how the source would rest on the
    destination, one of `PLACEMENTS` ("awkward": a destination it does not
    fit, kept on purpose as a stress share), or "" when not known.
    """

    text: str
    instruction_class: str
    spans: tuple[EntitySpan, ...]
    ambiguity: str = "unambiguous"
    src_index: int | None = None
    dst_index: int | None = None
    named_index: int | None = None
    name: str | None = None
    template_id: str = ""
    scene_id: str = ""
    view: str = ""
    placement: str = ""
    meta: dict[str, Any] = field(default_factory=dict, compare=False)

    def to_dict(self) -> dict[str, Any]:
        return {
            "text": self.text,
            "instruction_class": self.instruction_class,
            "spans": [s.to_dict() for s in self.spans],
            "ambiguity": self.ambiguity,
            "src_index": self.src_index,
            "dst_index": self.dst_index,
            "named_index": self.named_index,
            "name": self.name,
            "template_id": self.template_id,
            "scene_id": self.scene_id,
            "view": self.view,
            "placement": self.placement,
            "meta": dict(self.meta),
        }

    @classmethod
    def from_dict(cls, raw: dict[str, Any]) -> Instruction:
        def opt(key: str) -> int | None:
            value = raw.get(key)
            return None if value is None else int(value)

        return cls(
            text=str(raw["text"]),
            instruction_class=str(raw["instruction_class"]),
            spans=tuple(EntitySpan.from_dict(s) for s in raw.get("spans", ())),
            ambiguity=str(raw.get("ambiguity", "unambiguous")),
            src_index=opt("src_index"),
            dst_index=opt("dst_index"),
            named_index=opt("named_index"),
            name=raw.get("name"),
            template_id=str(raw.get("template_id", "")),
            scene_id=str(raw.get("scene_id", "")),
            view=str(raw.get("view", "")),
            placement=str(raw.get("placement") or ""),
            meta=dict(raw.get("meta", {})),
        )
