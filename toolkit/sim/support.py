"""Where one object can rest on another: each object's support surface, and the fit rule.

An object's `Support` is derived by its shape builder (`toolkit.sim.objects`)
from the same parameters that make its collision geoms, never typed in the
catalog:

- ``in``: a floor inside walls at least `IN_MIN_WALL_M` high (bowls, open
  boxes, the basket); the size is the free opening between the walls.
- ``on``: a carrier, i.e. a floor inside low walls (trays), or a flat top at
  most `CARRIER_MAX_HEIGHT_M` high and at least `CARRIER_MIN_SIDE_M` on its
  short side (a plate, a book lying flat).
- ``top``: any other flat, horizontal top face (a box's lid, a can's lid, a
  jar's lid, a cube). Cups and mugs collide as closed cylinders, so physically
  their rim is a top, not an opening.

Objects whose top is curved (fruit, balls, toy animals, pens) have no support.

The fit rule (`placement`): the source can rest on a support when its
footprint, whatever its yaw (the bounding circle of its collision geoms),
fits the support's short side with `PLACE_MARGIN_M` to spare on each side:
the skills place the held object's centre over the centre of the
destination's visible points, and one view locates both to about a
centimetre. A pair that does not fit is ``""`` (an awkward destination).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from toolkit.sim.catalog import Catalog
    from toolkit.sim.objects import Footprint

SUPPORT_KINDS = ("in", "on", "top")
# Walls this high make a container that objects go "in"; lower walls make a tray ("on").
IN_MIN_WALL_M = 0.04
# A flat top at most this high with a short side at least this long is a carrier ("on").
CARRIER_MAX_HEIGHT_M = 0.03
CARRIER_MIN_SIDE_M = 0.12
# Free space kept on each side of the source's footprint for the skills' placing error.
PLACE_MARGIN_M = 0.015


@dataclass(frozen=True)
class Support:
    """A horizontal surface another object can rest on, in the object's own frame (metres).

    kind: one of `SUPPORT_KINDS`. size_xy_m: the usable extent along the
    object's x and y (for a round surface both are its diameter; for a
    container, the opening between its walls). height_m: the surface's height
    above the object's base (a container's floor, else the top face).
    wall_m: how far walls rise above the surface (0 for a top). round: a disc
    rather than a rectangle. offset_xy_m: the surface's centre relative to the
    object's origin.
    """

    kind: str
    size_xy_m: tuple[float, float]
    height_m: float
    wall_m: float = 0.0
    round: bool = False
    offset_xy_m: tuple[float, float] = (0.0, 0.0)

    @property
    def short_side_m(self) -> float:
        return min(self.size_xy_m)

    @property
    def receptacle(self) -> str:
        """ "in" or "on" for a container or carrier, "" for a mere top."""
        return self.kind if self.kind in ("in", "on") else ""


def flat_top(
    size_xy_m: tuple[float, float],
    height_m: float,
    *,
    round: bool = False,
    offset_xy_m: tuple[float, float] = (0.0, 0.0),
) -> Support:
    """The support of a flat top face: a carrier ("on") when low and wide, else a "top"."""
    carrier = height_m <= CARRIER_MAX_HEIGHT_M and min(size_xy_m) >= CARRIER_MIN_SIDE_M
    return Support("on" if carrier else "top", size_xy_m, height_m, 0.0, round, offset_xy_m)


def walled_floor(
    size_xy_m: tuple[float, float], floor_m: float, wall_top_m: float, *, round: bool = False
) -> Support:
    """The support of a floor inside walls: "in" for walls of `IN_MIN_WALL_M` or more, else "on"."""
    wall = wall_top_m - floor_m
    return Support("in" if wall >= IN_MIN_WALL_M else "on", size_xy_m, floor_m, wall, round)


def rests(source_radius_m: float, support: Support | None) -> bool:
    """Whether a source whose footprint has this bounding radius fits the support (module docstring)."""
    if support is None:
        return False
    return 2 * source_radius_m + 2 * PLACE_MARGIN_M <= support.short_side_m


@dataclass(frozen=True)
class SupportTable:
    """Every catalog object's footprint and support, built once from the shape builders."""

    footprints: Mapping[str, Footprint]

    @classmethod
    def of(cls, catalog: Catalog) -> SupportTable:
        from toolkit.sim.objects import footprint

        return cls({obj.id: footprint(obj, catalog) for obj in catalog})

    def support(self, object_id: str) -> Support | None:
        return self.footprints[object_id].support

    def receptacle(self, object_id: str) -> str:
        """ "in" / "on" when the object is a container or a carrier, else ""."""
        support = self.support(object_id)
        return "" if support is None else support.receptacle

    def placement(self, src_id: str, dst_id: str) -> str:
        """The kind of support the source would rest on ("in", "on", "top"), or "" when it does not fit."""
        support = self.support(dst_id)
        if src_id == dst_id or not rests(self.footprints[src_id].radius_m, support):
            return ""
        assert support is not None
        return support.kind

    def preposition(self, dst_id: str) -> str:
        """ "in" for a container ("put it in the bowl"), else "on" (a carrier, a top, or nothing)."""
        return "in" if self.receptacle(dst_id) == "in" else "on"


@cache
def default_supports() -> SupportTable:
    """The support table of the shipped catalog (built once per process; it is immutable)."""
    from toolkit.sim.catalog import default_catalog

    return SupportTable.of(default_catalog())
