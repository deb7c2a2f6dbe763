"""Spatial relations in a phrase, resolved with the boxes' geometry instead of the network's guess.

The CPU-sized network grounds a plain reference ("the green mug") well but a
relational one ("the food on the left", "the can in front of the bunny")
poorly: on the development sets it put about half of them on a wrong object
of the right kind, or on the landmark. What the relation asks is geometry the
predictor can read off its own inputs, so this step does that part:

1. `parse_relation` finds a relation cue in the phrase with an English
   lexicon (`BINARY_CUES`, `SUPERLATIVE_CUES`), written from how people
   say it, not from the generator's templates, and splits the phrase into
   the head ("the food") and, for a binary relation, the landmark ("the
   bunny").
2. The predictor runs its decoder again over the encoder's output with
   only the head left of the phrase ("Pop the food onto the tray": the
   cue's and the landmark's tokens hidden from the queries), and, for a
   binary relation, with only the landmark left. The queries that cover
   the head nearly as well as the best one (`CANDIDATE_SHARE`) are the
   candidates; the one that covers the landmark best is the landmark.
   (Read with the whole phrase, the queries take the relation and the
   network's guess with them; read with the head alone, they say which
   objects are of the kind.)
3. `pick_candidate` applies the relation to the candidates' places: the
   box centre's column for left and right (the viewer's left is the
   image's left) and the box's near depth from the depth image for front
   and back (nearer the camera is in front). A binary relation keeps the
   candidates that stand in it to the landmark; "next to" takes the one
   nearest it in the image (centre column and lower edge).

When no candidate fits, the network's own box stays. Only boxes change:
class, phrases and roles are the network's. `IMDETR(spatial_relations=False)`
turns the step off (the `relations` ablation of `nametk evaluate`).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from toolkit.boxes import iou_xyxy

# Binary relations first: "on the left of the bowl" holds a superlative cue too.
Cues = tuple[tuple[str, tuple[str, ...]], ...]
BINARY_CUES: Cues = (
    ("left_of", ("to the left of", "on the left of", "left of")),
    ("right_of", ("to the right of", "on the right of", "right of")),
    ("in_front_of", ("in front of",)),
    ("behind", ("behind", "at the back of", "in back of")),
    ("next_to", ("next to", "beside", "nearest to", "near to", "near", "close to", "closest to(?! me)",
                 "by")),
)
SUPERLATIVE_CUES: Cues = (
    ("leftmost", ("leftmost", "on the far left", "on the very left", "on the left")),
    ("rightmost", ("rightmost", "on the far right", "on the very right", "on the right")),
    ("frontmost", ("nearest", "closest to me", "closest", "at the very front", "at the front", "frontmost",
                   "in front")),
    ("backmost", ("farthest from me", "furthest from me", "farthest", "furthest", "at the very back",
                  "at the back", "backmost")),
)
SUPERLATIVES = tuple(relation for relation, _ in SUPERLATIVE_CUES)
# A query is a candidate when it covers the head at least this share of the best query's
# coverage (chosen on the development sets, seeds 0 and 500, among 0.3, 0.5, 0.7, 0.85).
CANDIDATE_SHARE = 0.7
# The box's inner part whose near depth stands for the object (the border holds table).
_INNER = 0.2
_NEAR_PERCENTILE = 30
_SAME_BOX_IOU = 0.5


@dataclass(frozen=True)
class RelationParse:
    """A relational phrase split into its parts: ``head`` is the phrase without the relation
    ("the food", "the white one"); ``landmark`` is the object it is placed against, or None
    for a superlative ("on the left"); ``cue`` and ``length``: the cue's characters
    ``[start, end)`` in the phrase and the phrase's length."""

    relation: str
    head: str
    landmark: str | None
    cue: tuple[int, int]
    length: int

    def left_out(self, part: str) -> tuple[int, int]:
        """The characters of the phrase to leave out to read only `part` ("head" or "landmark"):
        the cue and what follows it for a binary head, the cue for a superlative's head, the head
        and the cue for the landmark."""
        if part == "landmark":
            return 0, self.cue[1]
        return (self.cue[0], self.length) if self.landmark is not None else self.cue


def _tidy(text: str) -> str:
    return re.sub(r"\s+", " ", text).strip(" ,")


def _find(words: tuple[str, ...], phrase: str) -> re.Match[str] | None:
    # Alternatives in the order given, longest first, so "on the far left" is one cue.
    return re.search(r"\b(?:" + "|".join(words) + r")\b", phrase, re.IGNORECASE)


def parse_relation(phrase: str) -> RelationParse | None:
    """The relation a phrase uses and its parts, or None when it uses none."""
    for relation, words in BINARY_CUES:
        cue = _find(words, phrase)
        if cue is None:
            continue
        head, landmark = _tidy(phrase[: cue.start()]), _tidy(phrase[cue.end() :])
        if head and landmark:
            return RelationParse(relation, head, landmark, cue.span(), len(phrase))
    for relation, words in SUPERLATIVE_CUES:
        cue = _find(words, phrase)
        if cue is None:
            continue
        head = _tidy(phrase[: cue.start()] + " " + phrase[cue.end() :])
        if head:
            return RelationParse(relation, head, None, cue.span(), len(phrase))
    return None


@dataclass(frozen=True)
class Place:
    """Where a box is, as the relations read it: its centre's column (pixels, growing to the
    viewer's right), its lower edge's row (pixels) and its near depth (metres, growing away
    from the viewer; inf: no reading), with the pixel xyxy box itself."""

    column_px: float
    bottom_px: float
    depth_m: float
    box_xyxy: tuple[float, float, float, float]


def box_places(boxes_xyxy: np.ndarray, depth_m: np.ndarray) -> list[Place]:
    """The `Place` of each (N, 4) pixel xyxy box in a (H, W) depth image (0 = no reading)."""
    height, width = depth_m.shape
    places = []
    for x0, y0, x1, y1 in np.asarray(boxes_xyxy, dtype=np.float64).reshape(-1, 4):
        dx, dy = _INNER * (x1 - x0), _INNER * (y1 - y0)
        rows = slice(max(0, int(y0 + dy)), min(height, int(y1 - dy) + 1))
        cols = slice(max(0, int(x0 + dx)), min(width, int(x1 - dx) + 1))
        seen = depth_m[rows, cols]
        seen = seen[seen > 0]
        depth = float(np.percentile(seen, _NEAR_PERCENTILE)) if seen.size else float("inf")
        box = (float(x0), float(y0), float(x1), float(y1))
        places.append(Place(column_px=float(x0 + x1) / 2, bottom_px=float(y1), depth_m=depth, box_xyxy=box))
    return places


def best_query(mass: np.ndarray) -> int | None:
    """The query covering a part best (the landmark), None when no query covers it at all."""
    return int(mass.argmax()) if mass.size and float(mass.max()) > 0 else None


def candidates(head_mass: np.ndarray) -> list[int]:
    """Queries covering the head at least `CANDIDATE_SHARE` of the best one's coverage."""
    if head_mass.size == 0 or float(head_mass.max()) <= 0:
        return []
    floor = CANDIDATE_SHARE * float(head_mass.max())
    return [int(q) for q in np.flatnonzero(head_mass >= floor)]


def _holds(place: Place, landmark: Place, relation: str) -> bool:
    return {
        "left_of": place.column_px < landmark.column_px,
        "right_of": place.column_px > landmark.column_px,
        "in_front_of": place.depth_m < landmark.depth_m,
        "behind": place.depth_m > landmark.depth_m,
    }[relation]


def _image_distance(a: Place, b: Place) -> float:
    return float(np.hypot(a.column_px - b.column_px, a.bottom_px - b.bottom_px))


def pick_candidate(
    relation: str,
    cands: Sequence[int],
    places: Sequence[Place],
    head_mass: np.ndarray,
    landmark: int | None,
) -> int | None:
    """The candidate the relation picks, or None when none fits.

    Superlatives take the extreme candidate. Binary relations keep the candidates
    that stand in the relation to the landmark and take the one covering the head
    best, or, for "next to", the one nearest the landmark. A candidate whose box is
    mostly the landmark's (IoU > 0.5) is the landmark seen by another query.
    """
    if not cands:
        return None
    if relation in SUPERLATIVES:
        key = {
            "leftmost": lambda q: places[q].column_px,
            "rightmost": lambda q: -places[q].column_px,
            "frontmost": lambda q: places[q].depth_m,
            "backmost": lambda q: -places[q].depth_m,
        }[relation]
        return min(cands, key=key)
    if landmark is None:
        return None
    there = places[landmark]
    others = [q for q in cands if iou_xyxy(places[q].box_xyxy, there.box_xyxy) <= _SAME_BOX_IOU]
    if relation == "next_to":
        return min(others, key=lambda q: _image_distance(places[q], there), default=None)
    fitting = [q for q in others if _holds(places[q], there, relation)]
    return max(fitting, key=lambda q: float(head_mass[q]), default=None)
