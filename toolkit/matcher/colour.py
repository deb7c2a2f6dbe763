"""An object's colour relative to the table it stands on: a lamp-independent colour signature.

The embedding sees a 64x64 crop, where two objects of one shape whose bodies
differ by a nearby colour look alike, and a part of an object hidden behind
another changes the whole crop. The median colour of the pixels that are
left changes little in either case. What does change it is the light: a warm
bulb or a dim evening moves every colour in the scene. A camera's reading of
a surface is about the light times the surface's reflectance, channel by
channel (von Kries), so dividing the object's colour by the colour of the
table beside it, under the same light, cancels most of the lamp. The
signature is that ratio as log-chromaticity (log R/G, log B/G: no shading)
plus its log-brightness, weighted down (white and grey differ only there).

The table's colour is read from a crop's own pixels: those outside the
object's dilated mask that lie behind it (deeper than the object). A scene's
candidates share one light, so `scene_signatures` takes the median of their
table readings; memorised views may come from scenes under different lights,
so each view uses its own reading.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from toolkit.perception.crops import ObjectCrop

BRIGHTNESS_WEIGHT = 0.5  # relative weight of the log-brightness term in the distance (squared)
BEHIND_M = 0.01  # a pixel counts as table when at least this much deeper than the object's median
MIN_TABLE_PIXELS = 20


def object_colour(crop: ObjectCrop) -> np.ndarray:
    """The median RGB (3,) of the object's pixels, its mask eroded by one pixel (edges mix with the table)."""
    mask = crop.mask
    inner = cv2.erode(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    pixels = crop.rgb[inner if inner.sum() >= 10 else mask]
    return np.median(pixels.astype(np.float32), axis=0) + 1.0  # +1: no log of zero


def table_colour(crop: ObjectCrop) -> np.ndarray | None:
    """The median RGB (3,) of the crop's table pixels behind the object, or None when too few are seen."""
    mask = crop.mask
    near = cv2.dilate(mask.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
    depth = crop.depth_m
    behind = ~near & (depth > float(np.median(depth[mask])) + BEHIND_M)
    if behind.sum() < MIN_TABLE_PIXELS:
        return None
    return np.median(crop.rgb[behind].astype(np.float32), axis=0) + 1.0


def signature(colour: np.ndarray, table: np.ndarray) -> np.ndarray:
    """(3,) log R/G, log B/G and log-brightness of `colour` relative to `table`."""
    ratio = np.log(colour / table)
    return np.array([ratio[0] - ratio[1], ratio[2] - ratio[1], ratio.mean()], np.float32)


def view_signatures(crops: Sequence[ObjectCrop]) -> np.ndarray:
    """(N, 3) signatures, each against its own crop's table (crops from scenes under different lights).

    A crop with no table in sight uses the median of the others' readings.
    """
    tables = [table_colour(c) for c in crops]
    return _signatures(crops, tables, _median_table(tables))


def scene_signatures(crops: Sequence[ObjectCrop]) -> np.ndarray:
    """(N, 3) signatures of one scene's crops against the scene's table: the median of their readings."""
    tables = [table_colour(c) for c in crops]
    scene = _median_table(tables)
    return _signatures(crops, [scene] * len(crops), scene)


def colour_distance(candidates: np.ndarray, views: np.ndarray) -> np.ndarray:
    """(N,) each candidate signature's distance to the nearest memorised view's signature."""
    if len(candidates) == 0 or len(views) == 0:
        return np.zeros(len(candidates))
    diff = candidates[:, None, :] - views[None, :, :]
    weights = np.array([1.0, 1.0, BRIGHTNESS_WEIGHT])
    distances: np.ndarray = np.sqrt((diff**2 * weights).sum(axis=-1)).min(axis=1)
    return distances


def _median_table(tables: Sequence[np.ndarray | None]) -> np.ndarray | None:
    seen = [t for t in tables if t is not None]
    return np.median(np.stack(seen), axis=0) if seen else None


def _signatures(crops: Sequence[ObjectCrop], tables: Sequence[np.ndarray | None],
                fallback: np.ndarray | None) -> np.ndarray:
    rows = []
    for crop, table in zip(crops, tables, strict=True):
        # No table anywhere: the raw colour (a white table's reading), so the term degrades, not fails.
        reference = table if table is not None else fallback if fallback is not None else np.full(3, 256.0)
        rows.append(signature(object_colour(crop), reference))
    return np.stack(rows) if rows else np.zeros((0, 3), np.float32)
