"""Occlusion as a training augmentation: a crop of a partly hidden object, made from a whole one.

When something stands in front of an object, its RGB-D proposal covers only
the visible part: the crop is cut around that part (so it is framed and
scaled differently) and its metric size is smaller. `occlude_crops` makes
that crop from a crop of the whole object: it hides a band of the object
from one side (25-60% of its extent: what an object standing beside it in
front hides), cuts the square window around what is left with the same
margin as `toolkit.perception.crops.crop_object`, resizes it back, and
shrinks the size features by the same factor. Inputs are the network's
(N, C, S, S) float32 crops (RGB - 0.5, relative depth, mask: the object is
where the mask channel is 1) and (N, 2) log metric sizes.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from toolkit.perception.crops import CROP_MARGIN

HIDDEN_SHARE = (0.25, 0.6)
_MASK = 4
# Fewer object pixels than this left in a crop: hiding more would leave no object.
_MIN_LEFT_PX = 12


def occlude_crops(
    crops: np.ndarray, scalars: np.ndarray, rng: np.random.Generator, *, share: float
) -> tuple[np.ndarray, np.ndarray]:
    """A copy where each crop is occluded with probability `share` (see the module docstring)."""
    out, sizes = crops.copy(), scalars.copy()
    for k in np.flatnonzero(rng.random(len(crops)) < share):
        occluded = _occluded(crops[k], rng)
        if occluded is not None:
            out[k], scale = occluded
            sizes[k] = sizes[k] + np.log(scale).astype(np.float32)
    return out, sizes


def _occluded(crop: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray] | None:
    """(the re-framed crop, (width, height) scale of the object's box), or None for a tiny object."""
    ys, xs = np.nonzero(crop[_MASK] > 0.5)
    if xs.size < _MIN_LEFT_PX:
        return None
    x0, x1, y0, y1 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
    hidden = crop.copy()
    side = int(rng.integers(4))
    cut = float(rng.uniform(*HIDDEN_SHARE))
    if side < 2:  # from the left or the right
        edge = x0 + (x1 - x0) * (cut if side == 0 else 1 - cut)
        cols = np.arange(crop.shape[2])
        hidden[:, :, cols < edge if side == 0 else cols >= edge] = 0.0
    else:  # from below (an object in front) or above
        edge = y0 + (y1 - y0) * (1 - cut if side == 2 else cut)
        rows = np.arange(crop.shape[1])
        hidden[:, rows >= edge if side == 2 else rows < edge, :] = 0.0
    ys, xs = np.nonzero(hidden[_MASK] > 0.5)
    if xs.size < _MIN_LEFT_PX:
        return None
    nx0, nx1, ny0, ny1 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
    scale = np.array([(nx1 - nx0) / (x1 - x0), (ny1 - ny0) / (y1 - y0)], dtype=np.float64)
    return _reframed(hidden, (nx0, ny0, nx1, ny1)), scale


def _reframed(crop: np.ndarray, box: tuple[int, int, int, int]) -> np.ndarray:
    """The square window around `box` (crop pixels) with crop_object's margin, resized to the crop's size."""
    size = crop.shape[1]
    x0, y0, x1, y1 = box
    side = max(1, math.ceil(max(x1 - x0, y1 - y0) * (1 + 2 * CROP_MARGIN)))
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    wx0, wy0 = round(cx - side / 2), round(cy - side / 2)
    window = np.zeros((crop.shape[0], side, side), dtype=crop.dtype)
    ax0, ay0, ax1, ay1 = max(0, wx0), max(0, wy0), min(size, wx0 + side), min(size, wy0 + side)
    window[:, ay0 - wy0 : ay1 - wy0, ax0 - wx0 : ax1 - wx0] = crop[:, ay0:ay1, ax0:ax1]
    out = np.empty_like(crop)
    for c in range(crop.shape[0]):
        # Colour averages; depth and mask keep their values (as crop_tensor resizes them).
        mode = cv2.INTER_AREA if c < 3 and side > size else cv2.INTER_LINEAR if c < 3 else cv2.INTER_NEAREST
        out[c] = cv2.resize(window[c], (size, size), interpolation=mode)
    return out
