"""Records that flow into and out of I-MDETR.

Conventions (project-wide):
    boxes: pixel ``xyxy`` float32 in the image they belong to;
    text spans: Python character offsets ``[start, end)`` into the text.
"""

from __future__ import annotations

__all__ = [
    "BIO_TAGS",
    "BOXED_ENTITY_TYPES",
    "ENTITY_TYPES",
    "INSTRUCTION_CLASSES",
    "GroundingSample",
    "Prediction",
    "SampleLabels",
    "TargetPhrase",
    "TypedPhrase",
]

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

# The project-wide vocabularies live with the instruction records; re-exported here.
from toolkit.language.records import ENTITY_TYPES, INSTRUCTION_CLASSES

# BIO tags over the entity types: index 0 is "O", then B-/I- per type.
BIO_TAGS: tuple[str, ...] = (
    "O",
    *tuple(f"{prefix}-{entity}" for entity in ENTITY_TYPES for prefix in ("B", "I")),
)
# Entity types whose phrases point at an object in the image (used by BR).
BOXED_ENTITY_TYPES: tuple[str, ...] = ("object_to_be_named", "src", "dst")


@dataclass(frozen=True)
class TargetPhrase:
    """One typed span of the instruction and (optionally) the box it refers to.

    start, end: character offsets ``[start, end)`` into the instruction text.
    entity_type: one of `ENTITY_TYPES`.
    box_xyxy: pixel ``xyxy`` box, or None (e.g. a ``name`` span with no box).
    """

    start: int
    end: int
    entity_type: str
    box_xyxy: tuple[float, float, float, float] | None


@dataclass(frozen=True)
class GroundingSample:
    """One training/evaluation sample.

    rgb: (H, W, 3) uint8.
    depth_m: (H, W) float32 metres along the camera axis, 0 = no reading.
    text: the instruction.
    instruction_class: one of `INSTRUCTION_CLASSES`.
    phrases: the target phrases.
    proposals_xyxy: (N, 4) float32 pixel ``xyxy`` object proposals (N may be 0).
    """

    rgb: np.ndarray
    depth_m: np.ndarray
    text: str
    instruction_class: str
    phrases: tuple[TargetPhrase, ...]
    proposals_xyxy: np.ndarray


@dataclass(frozen=True)
class SampleLabels:
    """The labels of a `GroundingSample` without its pixels: what training keeps per sample.

    text, instruction_class, phrases: as in `GroundingSample`.
    image_wh: (W, H) pixels of the image the phrase boxes belong to.
    """

    text: str
    instruction_class: str
    phrases: tuple[TargetPhrase, ...]
    image_wh: tuple[int, int]

    @classmethod
    def of(cls, sample: GroundingSample) -> SampleLabels:
        height, width = sample.rgb.shape[:2]
        return cls(sample.text, sample.instruction_class, tuple(sample.phrases), (int(width), int(height)))


@dataclass(frozen=True)
class TypedPhrase:
    """A phrase the model extracted, with its grounding.

    text: ``instruction[start:end]``.
    start, end: character offsets ``[start, end)``.
    entity_type: one of `ENTITY_TYPES`.
    score: mean probability of the phrase's BIO tags, in [0, 1].
    box_xyxy: pixel ``xyxy`` box of the best-covering query, None if no query.
    box_score: soft-token/alignment mass of that query on the span, in [0, 1].
    proposal_index: the index, among the proposals given to `predict`, of the
        proposal that query started from (None with learned queries or no
        box). A trial picks and memorises with that proposal's mask, so no
        box is matched back to a proposal by overlap.
    role: in a pick-and-place reading, the role the role head gives the
        phrase, "src" (the object to move) or "dst" (where it goes); None
        for other classes or a checkpoint without the head.
    role_score: the head's probability of that role, in [0.5, 1] (0 when
        `role` is None).
    relation: the spatial relation that chose the box (`toolkit.model.relations`,
        e.g. "left_of", "leftmost"), "" when the network's own box stands.
    """

    text: str
    start: int
    end: int
    entity_type: str
    score: float
    box_xyxy: tuple[float, float, float, float] | None
    box_score: float
    proposal_index: int | None = None
    role: str | None = None
    role_score: float = 0.0
    relation: str = ""


@dataclass(frozen=True)
class Prediction:
    """What `Predictor.predict` returns for one instruction.

    instruction_class: argmax class, one of `INSTRUCTION_CLASSES`.
    class_probs: probability per class name (sums to 1).
    phrases: typed phrases decoded from the BIO tags, in text order.
    boxes_xyxy: (Q, 4) float32 pixel ``xyxy`` boxes of all queries.
    box_scores: (Q,) float32, 1 - P(no-object) per query.
    truncated: True when the text was longer than the token limit and cut.
    """

    instruction_class: str
    class_probs: dict[str, float]
    phrases: tuple[TypedPhrase, ...]
    boxes_xyxy: np.ndarray
    box_scores: np.ndarray
    truncated: bool = False

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready form (lists for arrays); `from_dict` gives back an equal prediction."""
        return {
            "instruction_class": self.instruction_class,
            "class_probs": dict(self.class_probs),
            "phrases": [asdict(p) for p in self.phrases],
            "boxes_xyxy": self.boxes_xyxy.tolist(),
            "box_scores": self.box_scores.tolist(),
            "truncated": self.truncated,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Prediction:
        """The inverse of `to_dict` (float32 values survive JSON exactly)."""
        phrases = tuple(
            TypedPhrase(**{**p, "box_xyxy": None if p["box_xyxy"] is None else tuple(p["box_xyxy"])})
            for p in data["phrases"]
        )
        return cls(
            instruction_class=data["instruction_class"],
            class_probs={str(k): float(v) for k, v in data["class_probs"].items()},
            phrases=phrases,
            boxes_xyxy=np.asarray(data["boxes_xyxy"], dtype=np.float32).reshape(-1, 4),
            box_scores=np.asarray(data["box_scores"], dtype=np.float32).reshape(-1),
            truncated=bool(data["truncated"]),
        )
