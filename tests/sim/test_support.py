"""Where objects can rest: every derived support checked against the collision geoms MuJoCo builds."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from toolkit.sim.catalog import default_catalog
from toolkit.sim.objects import add_object
from toolkit.sim.support import (
    PLACE_MARGIN_M,
    Support,
    SupportTable,
    default_supports,
    flat_top,
    rests,
    walled_floor,
)

BOX, CYLINDER, CAPSULE, SPHERE = (
    int(mujoco.mjtGeom.mjGEOM_BOX),
    int(mujoco.mjtGeom.mjGEOM_CYLINDER),
    int(mujoco.mjtGeom.mjGEOM_CAPSULE),
    int(mujoco.mjtGeom.mjGEOM_SPHERE),
)
TOL = 1e-6


def _collision_geoms(object_id: str) -> tuple[mujoco.MjModel, list[int]]:
    catalog = default_catalog()
    spec = mujoco.MjSpec()
    add_object(spec, catalog[object_id], catalog, body_name="o", pos=(0.0, 0.0, 0.0))
    model = spec.compile()
    body = model.body("o").id
    geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == body and model.geom_contype[g] != 0]
    return model, geoms


def _vertical(model: mujoco.MjModel, g: int) -> bool:
    """The geom's own z axis is the world's (a box or cylinder standing upright)."""
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, model.geom_quat[g])
    return bool(abs(rot.reshape(3, 3)[2, 2] - 1.0) < 1e-9)


def _top_z(model: mujoco.MjModel, g: int) -> float:
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, model.geom_quat[g])
    half = _half_extents(model, g)
    return float(model.geom_pos[g, 2] + np.abs(rot.reshape(3, 3))[2] @ half)


def _half_extents(model: mujoco.MjModel, g: int) -> np.ndarray:
    size, kind = model.geom_size[g], int(model.geom_type[g])
    if kind == BOX:
        return size.copy()
    if kind == CYLINDER:
        return np.array([size[0], size[0], size[1]])
    if kind == CAPSULE:
        return np.array([size[0], size[0], size[1] + size[0]])
    if kind == SPHERE:
        return np.array([size[0]] * 3)
    return size.copy()  # ellipsoid


def _xy_corners(model: mujoco.MjModel, g: int) -> np.ndarray:
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, model.geom_quat[g])
    half = _half_extents(model, g)
    signs = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)])
    return (signs * half @ rot.reshape(3, 3).T + model.geom_pos[g])[:, :2]


@pytest.mark.parametrize("obj", list(default_catalog()), ids=lambda o: o.id)
def test_support_is_the_built_geometry(obj) -> None:  # type: ignore[no-untyped-def]
    support = default_supports().support(obj.id)
    model, geoms = _collision_geoms(obj.id)
    tops = {g: _top_z(model, g) for g in geoms}
    highest = max(tops.values())
    flat = [g for g in geoms if int(model.geom_type[g]) in (BOX, CYLINDER) and _vertical(model, g)]
    if support is None:
        # Nothing flat reaches the top: a curved object.
        assert not [g for g in flat if abs(tops[g] - highest) < TOL]
        return
    if support.wall_m == 0:
        top = [g for g in flat if abs(tops[g] - support.height_m) < TOL]
        assert top and abs(support.height_m - highest) < TOL, "the support is the object's highest face"
        g = top[0]
        size = model.geom_size[g]
        want = (
            (2 * size[0], 2 * size[0]) if int(model.geom_type[g]) == CYLINDER else (2 * size[0], 2 * size[1])
        )
        assert support.size_xy_m == pytest.approx(want, abs=TOL)
        assert support.offset_xy_m == pytest.approx(tuple(model.geom_pos[g, :2]), abs=TOL)
        return
    # A floor inside walls: the floor's top is the surface, the walls rise wall_m above it and
    # leave the opening free, touching its edge.
    floors = [g for g in flat if abs(tops[g] - support.height_m) < TOL]
    assert floors
    walls = [g for g in geoms if g not in floors]
    assert walls and all(abs(tops[g] - (support.height_m + support.wall_m)) < TOL for g in walls)
    half_x, half_y = support.size_xy_m[0] / 2, support.size_xy_m[1] / 2
    gaps = []
    for g in walls:
        corners = _xy_corners(model, g)
        if support.round:
            # A wall slab's inner face lies at its centre distance minus half its thickness.
            centre = float(np.hypot(*model.geom_pos[g, :2]))
            gaps.append(centre - model.geom_size[g, 0] - half_x)
        else:
            x0, y0 = corners.min(axis=0)
            x1, y1 = corners.max(axis=0)
            outside_x = x1 <= -half_x + TOL or x0 >= half_x - TOL
            outside_y = y1 <= -half_y + TOL or y0 >= half_y - TOL
            assert outside_x or outside_y, f"wall geom {g} reaches into the opening"
            gaps.append(min(abs(abs(x0) - half_x), abs(abs(y0) - half_y)))
    assert min(gaps) == pytest.approx(0.0, abs=1e-4) and min(gaps) >= -TOL


def test_kinds_follow_the_geometry_not_the_name() -> None:
    supports = default_supports()
    kinds = {o.id: (supports.support(o.id) or Support("", (0, 0), 0)).kind for o in default_catalog()}
    assert kinds["white_bowl"] == kinds["cardboard_box"] == kinds["basket"] == "in"
    assert kinds["wooden_tray"] == kinds["white_plate"] == kinds["notebook"] == "on"
    assert kinds["cracker_box"] == kinds["cola_can"] == kinds["jam_jar"] == "top"
    # Cups collide as closed cylinders: what rests on them rests on their rim.
    assert kinds["red_cup"] == kinds["white_mug"] == "top"
    assert kinds["apple"] == kinds["tennis_ball"] == kinds["cat_figure"] == kinds["marker_pen"] == ""


def test_the_fit_rule_keeps_a_margin_around_the_footprint() -> None:
    plate = flat_top((0.22, 0.22), 0.012, round=True)
    assert plate.kind == "on"
    edge = 0.11 - PLACE_MARGIN_M
    assert rests(edge, plate) and not rests(edge + 0.001, plate)
    assert not rests(0.01, None)
    assert walled_floor((0.15, 0.2), 0.006, 0.03).kind == "on"  # low walls: a tray
    assert walled_floor((0.15, 0.2), 0.006, 0.09).kind == "in"
    assert flat_top((0.06, 0.09), 0.07).kind == "top"  # a box lid is not a carrier


def test_placement_of_catalog_pairs() -> None:
    supports = SupportTable.of(default_catalog())
    assert supports.placement("apple", "white_bowl") == "in"
    assert supports.placement("apple", "wooden_tray") == "on"
    assert supports.placement("apple", "cola_can") == ""  # a lid too small for an apple
    assert supports.placement("apple", "banana") == ""  # nothing rests on a banana
    assert supports.placement("banana", "white_bowl") == ""  # 17 cm long, the bowl opens 12 cm
    assert supports.placement("white_plate", "white_plate") == ""
    assert supports.preposition("white_bowl") == "in" and supports.preposition("cola_can") == "on"
    footprint = supports.footprints["banana"]
    assert math.isclose(footprint.radius_m, 0.085)
