"""What the instruction generator knows about one scene seen from one view.

A `SceneContext` lists every object on the table (visible or not) with its
world position and its box in the view. Only visible objects become targets;
every object counts as a distractor when testing whether a referring
expression is unique, because it is physically on the table.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from toolkit.errors import LanguageError

if TYPE_CHECKING:
    from toolkit.sim.render import ViewFrame
    from toolkit.sim.scene import SceneSpec

DEFAULT_MIN_VISIBLE_FRACTION = 0.3


@dataclass(frozen=True)
class ObjectInView:
    """One scene instance as seen from a view.

    `position_m` is the body's world xyz (metres); `box_xyxy` the pixel box of
    its visible part (None when not seen); `visible` is True when
    `visible_fraction` reaches the context's threshold.
    """

    index: int
    catalog_id: str
    position_m: tuple[float, float, float]
    visible: bool
    box_xyxy: tuple[float, float, float, float] | None
    visible_fraction: float


@dataclass(frozen=True)
class SceneContext:
    """A scene from one view; `world_from_camera` is 4x4, OpenCV convention (x right, y down, z forward)."""

    scene_id: str
    view: str
    objects: tuple[ObjectInView, ...]
    world_from_camera: np.ndarray

    @property
    def visible(self) -> tuple[ObjectInView, ...]:
        return tuple(o for o in self.objects if o.visible)

    @property
    def indices(self) -> tuple[int, ...]:
        return tuple(o.index for o in self.objects)

    def object(self, index: int) -> ObjectInView:
        for obj in self.objects:
            if obj.index == index:
                return obj
        raise LanguageError(f"scene {self.scene_id!r} has no object with index {index} (has {self.indices})")

    def require_visible(self) -> tuple[ObjectInView, ...]:
        """The visible objects; raises LanguageError for a scene with none."""
        seen = self.visible
        if not seen:
            raise LanguageError(
                f"scene {self.scene_id!r} view {self.view!r} has no visible object: nothing to refer to"
            )
        return seen


def context_from_view(
    spec: SceneSpec,
    frame: ViewFrame,
    *,
    scene_id: str,
    min_visible_fraction: float = DEFAULT_MIN_VISIBLE_FRACTION,
) -> SceneContext:
    """Build the context of a rendered view: positions from the spec, boxes from the frame."""
    if not 0.0 <= min_visible_fraction <= 1.0:
        raise LanguageError(f"min_visible_fraction must be in [0, 1], got {min_visible_fraction}")
    objects = []
    for k, placed in enumerate(spec.objects):
        box = frame.box_of(k)
        fraction = box.visible_fraction if box is not None else 0.0
        x, y, z = (float(v) for v in placed.pos_m)
        objects.append(
            ObjectInView(
                index=k,
                catalog_id=placed.catalog_id,
                position_m=(x, y, z),
                visible=box is not None and fraction >= min_visible_fraction,
                box_xyxy=box.box_xyxy if box is not None else None,
                visible_fraction=fraction,
            )
        )
    return SceneContext(
        scene_id=scene_id,
        view=frame.view,
        objects=tuple(objects),
        world_from_camera=np.asarray(frame.world_from_camera, dtype=np.float64),
    )


def hand_built_context(
    placements: list[tuple[str, tuple[float, float, float]]],
    *,
    world_from_camera: np.ndarray,
    scene_id: str = "hand-built",
    view: str = "front",
) -> SceneContext:
    """A context from (catalog_id, world xyz) pairs, every object visible (tests, tools)."""
    objects = tuple(
        ObjectInView(
            index=k, catalog_id=cid, position_m=pos, visible=True, box_xyxy=None, visible_fraction=1.0
        )
        for k, (cid, pos) in enumerate(placements)
    )
    return SceneContext(
        scene_id=scene_id,
        view=view,
        objects=objects,
        world_from_camera=np.asarray(world_from_camera, dtype=np.float64),
    )
