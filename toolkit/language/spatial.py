"""Spatial relations between objects, from the viewer's perspective.

Positions are projected onto the table plane along the camera's horizontal
axes: `lateral_m` grows to the viewer's right (the camera x axis, OpenCV
convention), `depth_m` grows away from the viewer (the camera z axis,
flattened onto the table). "Left of", "in front of" (nearer the viewer),
"behind" and superlatives ("the leftmost") are decided on these two numbers
with margins, so that a relation is only used when a person would agree.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from toolkit.errors import LanguageError
from toolkit.language.context import SceneContext

SUPERLATIVES = ("leftmost", "rightmost", "frontmost", "backmost")
BINARY = ("left_of", "right_of", "in_front_of", "behind", "next_to")
RELATIONS = SUPERLATIVES + BINARY
# The target must beat every other candidate by this much (metres) ...
STRICT_MARGIN_M = 0.04
# ... and the relation's direction must dominate the other direction by this ratio.
STRICT_RATIO = 1.0
# A distractor that satisfies the relation even loosely makes it ambiguous.
LOOSE_RATIO = 0.5
NEXT_TO_MAX_M = 0.2


@dataclass(frozen=True)
class ViewerPosition:
    """An object's table-plane position seen from the camera (metres)."""

    lateral_m: float
    depth_m: float


def viewer_positions(context: SceneContext) -> dict[int, ViewerPosition]:
    """Table-plane (lateral, depth) of every object of the context, by instance index."""
    world_from_camera = np.asarray(context.world_from_camera, dtype=np.float64)
    if world_from_camera.shape != (4, 4):
        raise LanguageError(f"world_from_camera must be 4x4, got shape {world_from_camera.shape}")
    origin = world_from_camera[:3, 3]
    right = _flat(world_from_camera[:3, 0], "x")
    forward = _flat(world_from_camera[:3, 2], "z")
    out = {}
    for obj in context.objects:
        offset = np.asarray(obj.position_m, dtype=np.float64) - origin
        out[obj.index] = ViewerPosition(lateral_m=float(offset @ right), depth_m=float(offset @ forward))
    return out


def _flat(axis: np.ndarray, name: str) -> np.ndarray:
    flat = np.array([axis[0], axis[1], 0.0])
    norm = float(np.linalg.norm(flat))
    if norm < 1e-6:
        raise LanguageError(f"camera {name} axis is vertical: left/right and front/back are undefined")
    return flat / norm


def _coordinate(position: ViewerPosition, relation: str) -> float:
    """A number that is smallest for the object the superlative picks."""
    return {
        "leftmost": position.lateral_m,
        "rightmost": -position.lateral_m,
        "frontmost": position.depth_m,
        "backmost": -position.depth_m,
    }[relation]


def superlative_candidates(
    group: Sequence[int], relation: str, positions: dict[int, ViewerPosition]
) -> tuple[int, ...]:
    """Members of `group` that could be "the leftmost" etc.: all within the margin of the extreme."""
    if not group:
        return ()
    values = {k: _coordinate(positions[k], relation) for k in group}
    best = min(values.values())
    return tuple(sorted(k for k, v in values.items() if v < best + STRICT_MARGIN_M))


def holds(a: ViewerPosition, landmark: ViewerPosition, relation: str, *, strict: bool) -> bool:
    """Whether `a` is `relation` of `landmark` (strict: clearly so; loose: arguably so)."""
    d_lat = a.lateral_m - landmark.lateral_m
    d_dep = a.depth_m - landmark.depth_m
    margin, ratio = (STRICT_MARGIN_M, STRICT_RATIO) if strict else (0.0, LOOSE_RATIO)
    if relation == "next_to":
        return float(np.hypot(d_lat, d_dep)) < NEXT_TO_MAX_M * (1.0 if strict else 1.25)
    along, across = {
        "left_of": (-d_lat, d_dep),
        "right_of": (d_lat, d_dep),
        "in_front_of": (-d_dep, d_lat),
        "behind": (d_dep, d_lat),
    }[relation]
    return along > margin and along >= ratio * abs(across)


def related_candidates(
    group: Sequence[int], landmark: int, relation: str, positions: dict[int, ViewerPosition]
) -> tuple[int, ...]:
    """Members of `group` (not the landmark) that arguably stand in `relation` to the landmark."""
    if relation not in BINARY:
        raise LanguageError(f"unknown spatial relation {relation!r}; known: {', '.join(BINARY)}")
    ref = positions[landmark]
    if relation == "next_to":
        return _nearest_candidates(group, landmark, positions)
    return tuple(
        sorted(k for k in group if k != landmark and holds(positions[k], ref, relation, strict=False))
    )


def _nearest_candidates(
    group: Sequence[int], landmark: int, positions: dict[int, ViewerPosition]
) -> tuple[int, ...]:
    ref = positions[landmark]
    near = {
        k: float(np.hypot(positions[k].lateral_m - ref.lateral_m, positions[k].depth_m - ref.depth_m))
        for k in group
        if k != landmark and holds(positions[k], ref, "next_to", strict=False)
    }
    if not near:
        return ()
    best = min(near.values())
    return tuple(sorted(k for k, d in near.items() if d < best + STRICT_MARGIN_M))
