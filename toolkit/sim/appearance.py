"""Render-time appearance: recoloured objects and changed lighting, applied to a compiled world.

The catalog is never edited: a variant is applied to a compiled world by
rewriting the geom and material colours of one object's body (and the
lights) in `model`, right before rendering. The matcher's training data
uses it for identities = (catalog id, variant); variant 0 is the catalog's
own look. Variant colours are a deterministic function of (catalog id,
variant), so every scene that shows an identity shows the same colours;
lighting and a small colour jitter are per-render nuisances drawn from the
generator passed in. (A variant that is a product of its own, with its own
catalog id, is a catalog variant: toolkit/sim/variants.py.)

Two lighting samplers: `sample_lighting`, the grey intensity and position
changes the matcher trains on, and `sample_other_lighting`, the lamps of a
home it never saw in training (warm or cool tints, dim evenings, a strong
side light), for the benchmark's hard tier.
"""

from __future__ import annotations

import colorsys
import zlib
from dataclasses import dataclass

import numpy as np

from toolkit.sim.world import World


@dataclass(frozen=True)
class Lighting:
    """Scales and offsets applied to the world's lights for one render.

    `tint_rgb` multiplies the colour of every light and of the ambient term
    (white = (1, 1, 1)); `ambient` is the headlight's ambient level.
    """

    diffuse_scale: float = 1.0
    ambient: float = 0.35
    shift_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tint_rgb: tuple[float, float, float] = (1.0, 1.0, 1.0)


def sample_lighting(rng: np.random.Generator, *, tint: float = 0.0) -> Lighting:
    """A random lighting change of the kind a lab sees over a day; with `tint` > 0 the light also
    gets a colour (each channel scaled by 1 - U(0, tint), the brightest back to 1)."""
    shift = rng.uniform(-0.4, 0.4, size=3)
    colour = (1.0, 1.0, 1.0)
    if tint > 0:
        channels = 1.0 - rng.uniform(0.0, tint, size=3)
        colour = _triple(channels / channels.max())
    return Lighting(diffuse_scale=float(rng.uniform(0.6, 1.35)), ambient=float(rng.uniform(0.2, 0.5)),
                    shift_m=(float(shift[0]), float(shift[1]), float(shift[2])), tint_rgb=colour)


# Light colours of a home (multipliers of white): a warm bulb (~2700 K), a cool daylight lamp.
WARM_TINT = (1.0, 0.78, 0.52)
COOL_TINT = (0.78, 0.9, 1.0)
OTHER_LIGHTINGS = ("warm_bulb", "cool_daylight", "dim_evening", "side_light")


def sample_other_lighting(rng: np.random.Generator, kind: str | None = None) -> tuple[str, Lighting]:
    """(kind, lighting) of a home lamp outside `sample_lighting`'s range (kind drawn when None)."""
    kind = kind or OTHER_LIGHTINGS[int(rng.integers(len(OTHER_LIGHTINGS)))]
    shift = _triple(rng.uniform(-0.3, 0.3, size=3))
    if kind == "warm_bulb":
        made = Lighting(float(rng.uniform(0.7, 1.0)), float(rng.uniform(0.2, 0.35)), shift, WARM_TINT)
    elif kind == "cool_daylight":
        made = Lighting(float(rng.uniform(0.9, 1.2)), float(rng.uniform(0.3, 0.45)), shift, COOL_TINT)
    elif kind == "dim_evening":
        made = Lighting(float(rng.uniform(0.3, 0.45)), float(rng.uniform(0.1, 0.18)), shift)
    elif kind == "side_light":
        side = float(rng.choice([-1.0, 1.0]))
        made = Lighting(float(rng.uniform(1.35, 1.6)), float(rng.uniform(0.12, 0.2)),
                        (side * float(rng.uniform(0.6, 0.9)), side * float(rng.uniform(0.6, 0.9)), -0.8))
    else:
        raise ValueError(f"unknown lighting kind {kind!r}; known: {', '.join(OTHER_LIGHTINGS)}")
    return kind, made


def _triple(v: np.ndarray) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


class AppearanceEditor:
    """Edits one world's colours and lights; `reset` restores what it found."""

    def __init__(self, world: World) -> None:
        model = world.model
        self.world = world
        self._geom_rgba = model.geom_rgba.copy()
        self._mat_rgba = model.mat_rgba.copy()
        self._light_diffuse = model.light_diffuse.copy()
        self._light_pos = model.light_pos.copy()
        self._ambient = model.vis.headlight.ambient.copy()
        self._head_diffuse = model.vis.headlight.diffuse.copy()

    def reset(self) -> None:
        model = self.world.model
        model.geom_rgba[:] = self._geom_rgba
        model.mat_rgba[:] = self._mat_rgba
        model.light_diffuse[:] = self._light_diffuse
        model.light_pos[:] = self._light_pos
        model.vis.headlight.ambient[:] = self._ambient
        model.vis.headlight.diffuse[:] = self._head_diffuse

    def recolour(self, index: int, catalog_id: str, variant: int, *, rng: np.random.Generator,
                 jitter: float = 0.03, near: bool = False) -> None:
        """Give instance `index` the colours of `variant` (0 = catalog colours) plus a small jitter;
        `near` takes the variant's nearby colour change (`variant_transform`)."""
        model = self.world.model
        body = self.world.instances[index].body_id
        geoms = np.flatnonzero(model.geom_bodyid == body)
        transform = variant_transform(catalog_id, variant, near=near)
        for g in geoms:
            model.geom_rgba[g, :3] = _jittered(transform.apply(self._geom_rgba[g, :3]), rng, jitter)
            mat = int(model.geom_matid[g])
            if mat >= 0:
                model.mat_rgba[mat, :3] = _jittered(transform.apply(self._mat_rgba[mat, :3]), rng, jitter)

    def light(self, lighting: Lighting) -> None:
        model = self.world.model
        tint = np.asarray(lighting.tint_rgb)
        model.light_diffuse[:] = np.clip(self._light_diffuse * lighting.diffuse_scale * tint, 0, 1)
        model.light_pos[:] = self._light_pos + np.asarray(lighting.shift_m)
        model.vis.headlight.ambient[:] = lighting.ambient * tint
        model.vis.headlight.diffuse[:] = np.clip(self._head_diffuse * tint, 0, 1)


@dataclass(frozen=True)
class VariantTransform:
    """A colour change in HSV: hue rotation, saturation/value scales, and a tint for greys."""

    hue_shift: float = 0.0
    saturation_scale: float = 1.0
    value_scale: float = 1.0
    grey_hue: float = 0.0
    grey_saturation: float = 0.0

    def apply(self, rgb: np.ndarray) -> np.ndarray:
        h, s, v = colorsys.rgb_to_hsv(*(float(c) for c in np.clip(rgb, 0, 1)))
        if s < 0.15:
            # Hue rotation does nothing to white, grey and black: tint them instead.
            h, s = self.grey_hue, max(s, self.grey_saturation)
        h = (h + self.hue_shift) % 1.0
        s = min(1.0, s * self.saturation_scale)
        v = min(1.0, max(0.05, v * self.value_scale))
        return np.asarray(colorsys.hsv_to_rgb(h, s, v))


def variant_transform(catalog_id: str, variant: int, *, near: bool = False) -> VariantTransform:
    """The fixed colour change of identity (catalog_id, variant).

    `near`: a nearby colour instead of a far one (hue turned 0.03-0.09 either way, saturation and
    value within 15%), the look-alike a home has beside the object (two mugs of one shape).
    """
    if variant == 0 and not near:
        return VariantTransform()
    rng = np.random.default_rng(zlib.crc32(f"{catalog_id}#{'near' if near else ''}{variant}".encode()))
    if near:
        return VariantTransform(
            hue_shift=float(rng.choice([-1, 1]) * rng.uniform(0.03, 0.09)),
            saturation_scale=float(rng.uniform(0.85, 1.15)),
            value_scale=float(rng.uniform(0.85, 1.15)),
            grey_hue=float(rng.uniform(0, 1)),
            grey_saturation=float(rng.uniform(0.15, 0.3)),
        )
    return VariantTransform(
        hue_shift=float(rng.uniform(0.12, 0.88)),
        saturation_scale=float(rng.uniform(0.7, 1.3)),
        value_scale=float(rng.uniform(0.65, 1.2)),
        grey_hue=float(rng.uniform(0, 1)),
        grey_saturation=float(rng.uniform(0.35, 0.8)),
    )


def _jittered(rgb: np.ndarray, rng: np.random.Generator, jitter: float) -> np.ndarray:
    return np.clip(rgb * (1 + rng.uniform(-jitter, jitter, size=3)), 0, 1)
