"""Build catalog objects as MuJoCo bodies from primitives and meshes made in code.

Each template below turns a catalog `shape` table into geoms on one body
whose origin is the centre of the object's footprint at its bottom (z = 0 is
where it rests). Visual-only detail (labels, bands, eyes) does not collide,
so the physics sees simple shapes that settle and grasp reliably.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from toolkit.errors import CatalogError
from toolkit.sim.catalog import Catalog, CatalogObject
from toolkit.sim.support import Support, flat_top, walled_floor

G = mujoco.mjtGeom
# Objects are hollow-ish household things, not solid water: a lower density
# keeps them light enough for a robust grasp.
OBJECT_DENSITY = 350.0
OBJECT_FRICTION = (1.0, 0.01, 0.002)
# Contacts with a container's floor are stiffer than MuJoCo's default (time constant 0.02 s): at the
# default, a toy dropped from a box's rim (about 1.2 m/s) sank further than the 5-6 mm floor and came
# to rest on the table under it, judged "on the table". 0.01 s is 5 timesteps, stiff but stable.
FLOOR_SOLREF = (0.01, 1.0)


@dataclass(frozen=True)
class Footprint:
    """Placement extent of a built object: bounding radius in xy and height, metres; and where another
    object can rest on it (`toolkit.sim.support`), derived from the same parameters as its collision
    geoms (None: its top is curved)."""

    radius_m: float
    height_m: float
    support: Support | None = None


class _Builder:
    """Adds geoms for one object to one body; knows the spec and the colours."""

    def __init__(self, spec: mujoco.MjSpec, body: Any, catalog: Catalog, prefix: str) -> None:
        self.spec, self.body, self.catalog, self.prefix = spec, body, catalog, prefix
        self._count = 0

    def rgba(self, color: str, alpha: float = 1.0) -> list[float]:
        return [*self.catalog.rgb(color), alpha]

    def geom(
        self,
        kind: Any,
        size: tuple[float, ...],
        pos: tuple[float, float, float],
        color: str,
        *,
        collide: bool = True,
        quat: tuple[float, float, float, float] | None = None,
        alpha: float = 1.0,
        material: str = "",
        mesh: str = "",
        floor: bool = False,
    ) -> None:
        g = self.body.add_geom()
        g.name = f"{self.prefix}g{self._count}"
        self._count += 1
        g.type = kind
        g.size = [*size, 0.0, 0.0, 0.0][:3]
        g.pos = list(pos)
        if quat is not None:
            g.quat = list(quat)
        g.rgba = self.rgba(color, alpha)
        if material:
            g.material = material
        if mesh:
            g.meshname = mesh
        if collide:
            g.density = OBJECT_DENSITY
            g.friction = list(OBJECT_FRICTION)
            g.condim = 6  # with rolling friction, so round things come to rest
            if floor:  # its contacts take the floor's stiffness, whatever touches it
                g.priority = 1
                g.solref = list(FLOOR_SOLREF)
        else:
            g.contype = 0
            g.conaffinity = 0
            g.density = 0.0
            g.group = 1

    def pattern(self, name: str, color_a: str, color_b: str, repeat: float = 4.0) -> str:
        """A checker material: a procedural texture made by MuJoCo itself."""
        tex = self.spec.add_texture()
        tex.name = f"{self.prefix}{name}_tex"
        tex.type = mujoco.mjtTexture.mjTEXTURE_2D
        tex.builtin = mujoco.mjtBuiltin.mjBUILTIN_CHECKER
        tex.rgb1 = list(self.catalog.rgb(color_a))
        tex.rgb2 = list(self.catalog.rgb(color_b))
        tex.width = tex.height = 64
        mat = self.spec.add_material()
        mat.name = f"{self.prefix}{name}_mat"
        mat.textures = texture_slots(str(tex.name))
        mat.texrepeat = [repeat, repeat]
        mat.texuniform = True
        return str(mat.name)

    def lathe(self, name: str, profile: list[tuple[float, float]], segments: int = 24) -> str:
        """A closed surface of revolution around z from a (radius, z) profile loop."""
        verts: list[list[float]] = []
        for r, z in profile:
            for k in range(segments):
                a = 2 * math.pi * k / segments
                verts.append([r * math.cos(a), r * math.sin(a), z])
        faces: list[list[int]] = []
        n = len(profile)
        for i in range(n):
            j = (i + 1) % n
            for k in range(segments):
                k2 = (k + 1) % segments
                a, b = i * segments + k, i * segments + k2
                c, d = j * segments + k2, j * segments + k
                faces += [[a, b, c], [a, c, d]]
        mesh = self.spec.add_mesh()
        mesh.name = f"{self.prefix}{name}_mesh"
        mesh.uservert = np.asarray(verts, dtype=np.float32).ravel().tolist()
        mesh.userface = np.asarray(faces, dtype=np.int32).ravel().tolist()
        return str(mesh.name)


def texture_slots(rgb_texture: str) -> list[str]:
    """A material's ten texture-role slots with only the RGB role (slot 1) filled."""
    slots = [""] * 10
    slots[int(mujoco.mjtTextureRole.mjTEXROLE_RGB)] = rgb_texture
    return slots


def _axis_quat(axis: str, angle_rad: float) -> tuple[float, float, float, float]:
    half = angle_rad / 2
    s = math.sin(half)
    ax = {"x": (s, 0.0, 0.0), "y": (0.0, s, 0.0), "z": (0.0, 0.0, s)}[axis]
    return (math.cos(half), *ax)


ROT_Y90 = _axis_quat("y", math.pi / 2)
ROT_X90 = _axis_quat("x", math.pi / 2)


def _bottle(b: _Builder, p: Mapping[str, Any]) -> Footprint:
    r, h = float(p["radius"]), float(p["height"])
    neck = float(p.get("neck", 0.4)) * r
    body_h = 0.62 * h
    b.geom(G.mjGEOM_CYLINDER, (r, body_h / 2), (0, 0, body_h / 2), p["body"])
    b.geom(G.mjGEOM_ELLIPSOID, (r, r, 0.1 * h), (0, 0, body_h), p["body"])
    b.geom(G.mjGEOM_CYLINDER, (neck, 0.15 * h), (0, 0, 0.77 * h), p["body"])
    b.geom(G.mjGEOM_CYLINDER, (neck * 1.2, 0.04 * h), (0, 0, 0.96 * h), p["cap"])
    if "label" in p:
        b.geom(G.mjGEOM_CYLINDER, (r * 1.02, 0.12 * h), (0, 0, 0.3 * h), p["label"], collide=False)
    return Footprint(r, h, flat_top((2.4 * neck, 2.4 * neck), h, round=True))


def _dispenser(b: _Builder, p: Mapping[str, Any]) -> Footprint:
    r, h = float(p["radius"]), float(p["height"])
    body_h = 0.8 * h
    b.geom(G.mjGEOM_CYLINDER, (r, body_h / 2), (0, 0, body_h / 2), p["body"])
    b.geom(G.mjGEOM_CYLINDER, (0.3 * r, 0.06 * h), (0, 0, body_h + 0.06 * h), p["pump"])
    b.geom(G.mjGEOM_BOX, (0.9 * r, 0.3 * r, 0.04 * h), (0.4 * r, 0, 0.94 * h), p["pump"])
    if p.get("trigger"):
        b.geom(G.mjGEOM_BOX, (0.12 * r, 0.25 * r, 0.08 * h), (0.9 * r, 0, 0.84 * h), p["pump"], collide=False)
    return Footprint(1.3 * r, h, flat_top((1.8 * r, 0.6 * r), 0.98 * h, offset_xy_m=(0.4 * r, 0.0)))


def _can(b: _Builder, p: Mapping[str, Any]) -> Footprint:
    r, h = float(p["radius"]), float(p["height"])
    b.geom(G.mjGEOM_CYLINDER, (r, h / 2), (0, 0, h / 2), p["body"])
    b.geom(G.mjGEOM_CYLINDER, (r * 0.97, 0.004), (0, 0, h), p.get("lid", "silver"), collide=False)
    if "label" in p:
        b.geom(G.mjGEOM_CYLINDER, (r * 1.01, 0.22 * h), (0, 0, 0.5 * h), p["label"], collide=False)
    return Footprint(r, h, flat_top((2 * r, 2 * r), h, round=True))


def _cup(b: _Builder, p: Mapping[str, Any]) -> Footprint:
    r, h = float(p["radius"]), float(p["height"])
    alpha = float(p.get("alpha", 1.0))
    b.geom(G.mjGEOM_CYLINDER, (r, h / 2), (0, 0, h / 2), p["body"], alpha=alpha)
    # A dark disc just below the rim reads as the cup's open inside.
    b.geom(G.mjGEOM_CYLINDER, (0.88 * r, 0.002), (0, 0, h), "grey", collide=False, alpha=alpha)
    if "band" in p:
        b.geom(G.mjGEOM_CYLINDER, (r * 1.02, 0.18 * h), (0, 0, 0.5 * h), p["band"], collide=False)
    # The cup collides as a closed cylinder (its opening is only drawn): what rests on it rests on a top.
    return Footprint(r, h, flat_top((2 * r, 2 * r), h, round=True))


def _mug(b: _Builder, p: Mapping[str, Any]) -> Footprint:
    fp = _cup(b, p)
    r, h = fp.radius_m, fp.height_m
    handle = p.get("handle", p["body"])
    b.geom(G.mjGEOM_BOX, (0.012, 0.005, 0.3 * h), (r + 0.01, 0, 0.5 * h), handle)
    return Footprint(r + 0.022, h, fp.support)


def _jar(b: _Builder, p: Mapping[str, Any]) -> Footprint:
    r, h = float(p["radius"]), float(p["height"])
    b.geom(G.mjGEOM_CYLINDER, (r, 0.42 * h), (0, 0, 0.42 * h), p["body"])
    b.geom(G.mjGEOM_CYLINDER, (1.04 * r, 0.08 * h), (0, 0, 0.92 * h), p["lid"])
    return Footprint(1.04 * r, h, flat_top((2.08 * r, 2.08 * r), h, round=True))


def _box(b: _Builder, p: Mapping[str, Any]) -> Footprint:
    sx, sy, sz = (float(v) for v in p["size"])
    material = b.pattern("box", p["body"], p["label"]) if p.get("pattern") else ""
    b.geom(G.mjGEOM_BOX, (sx / 2, sy / 2, sz / 2), (0, 0, sz / 2), p["body"], material=material)
    if "label" in p and not p.get("ribbon"):
        b.geom(
            G.mjGEOM_BOX,
            (sx / 2 + 0.001, sy / 2 + 0.001, 0.15 * sz),
            (0, 0, 0.5 * sz),
            p["label"],
            collide=False,
        )
    if p.get("ribbon"):
        b.geom(
            G.mjGEOM_BOX, (sx / 2 + 0.001, 0.006, sz / 2 + 0.001), (0, 0, sz / 2), p["label"], collide=False
        )
        b.geom(
            G.mjGEOM_BOX, (0.006, sy / 2 + 0.001, sz / 2 + 0.001), (0, 0, sz / 2), p["label"], collide=False
        )
    return Footprint(math.hypot(sx, sy) / 2, sz, flat_top((sx, sy), sz))


def _book(b: _Builder, p: Mapping[str, Any]) -> Footprint:
    sx, sy, sz = (float(v) for v in p["size"])
    # One invisible box collides; covers and inset pages only show (no coplanar faces).
    b.geom(G.mjGEOM_BOX, (sx / 2, sy / 2, sz / 2), (0, 0, sz / 2), p["pages"], alpha=0.0)
    cover = 0.12 * sz
    b.geom(
        G.mjGEOM_BOX,
        (sx / 2 - 0.003, sy / 2 - 0.003, sz / 2 - cover),
        (0.002, 0, sz / 2),
        p["pages"],
        collide=False,
    )
    for z in (cover / 2, sz - cover / 2):
        b.geom(G.mjGEOM_BOX, (sx / 2, sy / 2, cover / 2), (0, 0, z), p["body"], collide=False)
    b.geom(
        G.mjGEOM_BOX, (0.003, sy / 2, sz / 2 - cover), (-sx / 2 + 0.003, 0, sz / 2), p["body"], collide=False
    )
    return Footprint(math.hypot(sx, sy) / 2, sz, flat_top((sx, sy), sz))


def _fruit(b: _Builder, p: Mapping[str, Any]) -> Footprint:
    r = float(p["radius"])
    squash, elongate = float(p.get("squash", 1.0)), float(p.get("elongate", 1.0))
    b.geom(G.mjGEOM_ELLIPSOID, (r * elongate, r, r * squash), (0, 0, r * squash), p["body"])
    if "stem" in p:
        b.geom(G.mjGEOM_CAPSULE, (0.003, 0.006), (0, 0, 2 * r * squash + 0.004), p["stem"], collide=False)
    return Footprint(r * elongate, 2 * r * squash)


def _banana(b: _Builder, p: Mapping[str, Any]) -> Footprint:
    length, r = float(p["length"]), float(p["radius"])
    seg = length / 3
    b.geom(G.mjGEOM_CAPSULE, (r, seg / 2), (0, 0, r), p["body"], quat=ROT_X90)
    tilt = math.radians(25)
    for side in (-1, 1):
        y = side * (seg / 2 + seg / 2 * math.cos(tilt))
        z = r + seg / 2 * math.sin(tilt)
        quat = _axis_quat("x", math.pi / 2 - side * tilt)
        b.geom(G.mjGEOM_CAPSULE, (0.9 * r, seg / 2), (0, y, z), p["body"], quat=quat)
        b.geom(
            G.mjGEOM_SPHERE,
            (0.5 * r,),
            (0, side * length * 0.5, z + seg / 2 * math.sin(tilt)),
            p["tip"],
            collide=False,
        )
    return Footprint(length / 2, 2 * r + seg * math.sin(tilt))


def _animal(b: _Builder, p: Mapping[str, Any]) -> Footprint:
    s = float(p.get("scale", 1.0))
    flat = 0.7 if p.get("flat") else 1.0
    body_z = 0.02 * s * flat
    b.geom(G.mjGEOM_ELLIPSOID, (0.03 * s, 0.021 * s, 0.02 * s * flat), (0, 0, body_z), p["body"])
    # Flat feet: an ellipsoid alone would rock and roll on the table.
    b.geom(G.mjGEOM_BOX, (0.022 * s, 0.014 * s, 0.003), (0, 0, 0.003), p["body"])
    head = (0.027 * s, 0, 0.042 * s * flat)
    b.geom(G.mjGEOM_SPHERE, (0.016 * s,), head, p["head"])
    b.geom(
        G.mjGEOM_ELLIPSOID,
        (0.02 * s, 0.014 * s, 0.008 * s),
        (0.004 * s, 0, 0.008 * s),
        p["accent"],
        collide=False,
    )
    hx, _, hz = head
    ears = p.get("ears", "")
    for side in (-1, 1):
        y = side * 0.009 * s
        if ears == "pointed":
            b.geom(
                G.mjGEOM_BOX,
                (0.004 * s, 0.004 * s, 0.007 * s),
                (hx - 0.002, y, hz + 0.016 * s),
                p["head"],
                collide=False,
                quat=_axis_quat("x", side * 0.3),
            )
        elif ears == "round":
            b.geom(
                G.mjGEOM_SPHERE, (0.006 * s,), (hx - 0.002, y * 1.3, hz + 0.014 * s), p["head"], collide=False
            )
        elif ears == "long":
            b.geom(
                G.mjGEOM_CAPSULE,
                (0.004 * s, 0.012 * s),
                (hx - 0.004, y, hz + 0.026 * s),
                p["head"],
                collide=False,
            )
        elif ears == "eyes":
            b.geom(G.mjGEOM_SPHERE, (0.006 * s,), (hx + 0.004, y, hz + 0.012 * s), p["accent"], collide=False)
    if ears == "beak":
        b.geom(
            G.mjGEOM_ELLIPSOID,
            (0.01 * s, 0.006 * s, 0.003 * s),
            (hx + 0.018 * s, 0, hz),
            p["accent"],
            collide=False,
        )
    if ears == "snout":
        b.geom(
            G.mjGEOM_CYLINDER,
            (0.006 * s, 0.004 * s),
            (hx + 0.017 * s, 0, hz),
            p["body"],
            collide=False,
            quat=ROT_Y90,
        )
    if p.get("tail"):
        b.geom(
            G.mjGEOM_CAPSULE,
            (0.004 * s, 0.008 * s),
            (-0.032 * s, 0, 0.03 * s),
            p["body"],
            collide=False,
            quat=_axis_quat("y", -0.6),
        )
    return Footprint(0.045 * s, 0.06 * s * flat)


def _elephant(b: _Builder, p: Mapping[str, Any]) -> Footprint:
    b.geom(G.mjGEOM_ELLIPSOID, (0.042, 0.03, 0.034), (0, 0, 0.034), p["body"])
    b.geom(G.mjGEOM_BOX, (0.03, 0.02, 0.003), (0, 0, 0.003), p["body"])
    b.geom(G.mjGEOM_SPHERE, (0.024,), (0.036, 0, 0.058), p["body"])
    b.geom(
        G.mjGEOM_CAPSULE, (0.007, 0.022), (0.07, 0, 0.07), p["body"], quat=_axis_quat("y", 0.9), collide=False
    )
    for side in (-1, 1):
        b.geom(
            G.mjGEOM_ELLIPSOID, (0.004, 0.016, 0.018), (0.03, side * 0.026, 0.062), p["accent"], collide=False
        )
    b.geom(G.mjGEOM_BOX, (0.018, 0.004, 0.012), (-0.025, 0, 0.075), p["accent"], collide=False)
    return Footprint(0.06, 0.09)


def _toothbrush(b: _Builder, p: Mapping[str, Any]) -> Footprint:
    length = float(p["length"])
    b.geom(G.mjGEOM_BOX, (0.008, length / 2, 0.006), (0, 0, 0.006), p["body"])
    b.geom(G.mjGEOM_BOX, (0.006, 0.012, 0.005), (0, length / 2 - 0.014, 0.017), p["bristles"], collide=False)
    return Footprint(length / 2, 0.022, flat_top((0.016, length), 0.012))


def _pen(b: _Builder, p: Mapping[str, Any]) -> Footprint:
    length, r = float(p["length"]), float(p["radius"])
    b.geom(G.mjGEOM_CAPSULE, (r, length / 2 - r), (0, 0, r), p["body"], quat=ROT_X90)
    b.geom(
        G.mjGEOM_CYLINDER, (r * 1.1, 0.02), (0, length / 2 - 0.02, r), p["cap"], quat=ROT_X90, collide=False
    )
    return Footprint(length / 2, 2 * r)


def _ball(b: _Builder, p: Mapping[str, Any]) -> Footprint:
    r = float(p["radius"])
    material = b.pattern("ball", p["body"], p["pattern"], repeat=2.0)
    b.geom(G.mjGEOM_SPHERE, (r,), (0, 0, r), p["body"], material=material)
    return Footprint(r, 2 * r)


def _cube(b: _Builder, p: Mapping[str, Any]) -> Footprint:
    s = float(p["size"])
    material = b.pattern("cube", p["body"], p["accent"], repeat=3.0)
    b.geom(G.mjGEOM_BOX, (s / 2, s / 2, s / 2), (0, 0, s / 2), p["body"], material=material)
    return Footprint(s * 0.71, s, flat_top((s, s), s))


def _sponge(b: _Builder, p: Mapping[str, Any]) -> Footprint:
    sx, sy, sz = (float(v) for v in p["size"])
    b.geom(G.mjGEOM_BOX, (sx / 2, sy / 2, 0.35 * sz), (0, 0, 0.35 * sz), p["body"])
    b.geom(G.mjGEOM_BOX, (sx / 2, sy / 2, 0.15 * sz), (0, 0, 0.85 * sz), p["top"])
    return Footprint(math.hypot(sx, sy) / 2, sz, flat_top((sx, sy), sz))


WALL_M = 0.006  # thickness of the base and walls of trays and open boxes


def _walls(b: _Builder, sx: float, sy: float, sz: float, color: str, material: str = "") -> Support:
    """A base and four walls: trays and open boxes that objects go on or in; returns the floor's support.

    The walls stand on the base, not on the table: only the base touches the table, which keeps
    the contacts of a resting tray at one box's (walls down to the table made 5 boxes' worth, and
    trays and boxes stepped several times slower).
    """
    t = WALL_M
    b.geom(G.mjGEOM_BOX, (sx / 2, sy / 2, t / 2), (0, 0, t / 2), color, material=material, floor=True)
    half, mid = (sz - t) / 2, (sz + t) / 2
    for sign in (-1, 1):
        b.geom(G.mjGEOM_BOX, (t / 2, sy / 2, half), (sign * (sx - t) / 2, 0, mid), color, material=material)
        b.geom(G.mjGEOM_BOX, (sx / 2, t / 2, half), (0, sign * (sy - t) / 2, mid), color, material=material)
    return walled_floor((sx - 2 * t, sy - 2 * t), t, sz)


def _tray(b: _Builder, p: Mapping[str, Any]) -> Footprint:
    sx, sy, sz = (float(v) for v in p["size"])
    return Footprint(math.hypot(sx, sy) / 2, sz, _walls(b, sx, sy, sz, p["body"]))


def _open_box(b: _Builder, p: Mapping[str, Any]) -> Footprint:
    sx, sy, sz = (float(v) for v in p["size"])
    material = b.pattern("weave", p["body"], "brown", repeat=8.0) if p.get("pattern") else ""
    return Footprint(math.hypot(sx, sy) / 2, sz, _walls(b, sx, sy, sz, p["body"], material))


def _bowl(b: _Builder, p: Mapping[str, Any]) -> Footprint:
    r, h = float(p["radius"]), float(p["height"])
    t = 0.005
    outer = [(0.45 * r, 0.0), (0.8 * r, 0.35 * h), (r, h)]
    inner = [(r - t, h), (0.8 * r - t, 0.35 * h + t), (0.45 * r - t, t)]
    profile = [(0.001, 0.0), *outer, *inner, (0.001, t)]
    mesh = b.lathe("bowl", profile)
    b.geom(G.mjGEOM_MESH, (), (0, 0, 0), p["body"], mesh=mesh, collide=False)
    # Physics sees a floor and a ring of wall slabs standing on it; a mesh would collide as its
    # convex hull. The floor reaches the slabs' inner faces (t / 2 inside the ring): an object
    # dropped anywhere inside rests on the bowl, never on the table, and only the floor touches
    # the table (slabs down to the table made 13 geoms' contacts, and bowls stepped ~10x slower).
    segments = 12
    rr = 0.78 * r
    opening = 2 * (rr - t / 2)
    b.geom(G.mjGEOM_CYLINDER, (opening / 2, t / 2), (0, 0, t / 2), p["body"], alpha=0.0, floor=True)
    for k in range(segments):
        a = 2 * math.pi * k / segments
        b.geom(
            G.mjGEOM_BOX,
            (t / 2, math.pi * rr / segments, (h - t) / 2),
            (rr * math.cos(a), rr * math.sin(a), (h + t) / 2),
            p["body"],
            alpha=0.0,
            quat=_axis_quat("z", a),
        )
    return Footprint(r, h, walled_floor((opening, opening), t, h, round=True))


def _plate(b: _Builder, p: Mapping[str, Any]) -> Footprint:
    r = float(p["radius"])
    b.geom(G.mjGEOM_CYLINDER, (r, 0.006), (0, 0, 0.006), p["body"])
    b.geom(G.mjGEOM_CYLINDER, (0.7 * r, 0.0005), (0, 0, 0.0125), "silver", collide=False, alpha=0.3)
    return Footprint(r, 0.013, flat_top((2 * r, 2 * r), 0.012, round=True))


TEMPLATES: Mapping[str, Callable[[_Builder, Mapping[str, Any]], Footprint]] = {
    "bottle": _bottle,
    "dispenser": _dispenser,
    "can": _can,
    "cup": _cup,
    "mug": _mug,
    "jar": _jar,
    "box": _box,
    "book": _book,
    "fruit": _fruit,
    "banana": _banana,
    "animal": _animal,
    "elephant": _elephant,
    "toothbrush": _toothbrush,
    "pen": _pen,
    "ball": _ball,
    "cube": _cube,
    "sponge": _sponge,
    "tray": _tray,
    "open_box": _open_box,
    "bowl": _bowl,
    "plate": _plate,
}


def add_object(
    spec: mujoco.MjSpec,
    obj: CatalogObject,
    catalog: Catalog,
    *,
    body_name: str,
    pos: tuple[float, float, float],
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0),
) -> Footprint:
    """Add `obj` as a free body named `body_name`; its geoms are named `<body_name>/gK`."""
    template = TEMPLATES.get(str(obj.shape.get("template", "")))
    if template is None:
        raise CatalogError(
            f"object {obj.id!r} uses unknown shape template {obj.shape.get('template')!r}; "
            f"known: {', '.join(sorted(TEMPLATES))}"
        )
    body = spec.worldbody.add_body()
    body.name = body_name
    body.pos = list(pos)
    body.quat = list(quat)
    joint = body.add_freejoint()
    joint.name = f"{body_name}/free"
    try:
        return template(_Builder(spec, body, catalog, f"{body_name}/"), obj.shape)
    except KeyError as exc:
        raise CatalogError(f"object {obj.id!r}: shape lacks parameter {exc.args[0]!r}") from None


def footprint(obj: CatalogObject, catalog: Catalog) -> Footprint:
    """The footprint of an object without building a world (builds it in a scratch spec)."""
    return add_object(mujoco.MjSpec(), obj, catalog, body_name="probe", pos=(0.0, 0.0, 0.0))
