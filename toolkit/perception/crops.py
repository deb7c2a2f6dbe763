"""Object crops: the RGB-D patch of one object, and the fixed-size network input made from it.

A crop is cut square around the object's box (with a margin) so that the
object's aspect ratio survives the resize. The network input is
(CROP_CHANNELS, CROP_SIZE, CROP_SIZE) float32: RGB in [0, 1] minus 0.5 with
the background (outside the dilated object mask) set to 0, depth relative
to the object's median depth in units of DEPTH_SCALE_M (clipped to +-1, 0 off
the object), and the mask. Two scalars go with it: log metric width and
height of the box (metres, from the median depth and the focal lengths),
because same-category objects often differ mainly in size.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from toolkit.errors import PerceptionError
from toolkit.sim.cameras import Intrinsics

CROP_SIZE = 64
CROP_CHANNELS = 5
N_SCALARS = 2
CROP_MARGIN = 0.12
DEPTH_SCALE_M = 0.1
MIN_CROP_PX = 4


@dataclass(frozen=True)
class ObjectCrop:
    """The square RGB-D patch around one object, at the image's resolution.

    rgb (S, S, 3) uint8, depth_m (S, S) float32 (0 = no reading), mask (S, S)
    bool; box_xyxy is the object's box in the source image (pixels);
    size_m (width, height) of that box in metres at the object's depth.
    """

    rgb: np.ndarray
    depth_m: np.ndarray
    mask: np.ndarray
    box_xyxy: tuple[float, float, float, float]
    size_m: tuple[float, float]


def crop_object(
    rgb: np.ndarray,
    depth_m: np.ndarray,
    box_xyxy: Sequence[float],
    *,
    intrinsics: Intrinsics,
    mask: np.ndarray | None = None,
) -> ObjectCrop:
    """Cut the square patch around `box_xyxy` (pixel xyxy) out of an RGB-D image.

    `mask` (H, W) bool marks the object's pixels (a proposal's mask); without
    it, pixels of the box with a depth reading count as the object. Raises
    PerceptionError for an empty or out-of-image box, or a box with no depth.
    """
    h, w = depth_m.shape
    if rgb.shape[:2] != (h, w):
        raise PerceptionError(f"rgb {rgb.shape[:2]} and depth {depth_m.shape} differ in size")
    x0, y0, x1, y1 = (float(v) for v in box_xyxy)
    cx0, cy0, cx1, cy1 = max(0.0, x0), max(0.0, y0), min(float(w), x1), min(float(h), y1)
    if cx1 - cx0 < MIN_CROP_PX or cy1 - cy0 < MIN_CROP_PX:
        raise PerceptionError(f"empty crop: box {[round(v, 1) for v in (x0, y0, x1, y1)]} has less than "
                           f"{MIN_CROP_PX} px inside the {w}x{h} image")
    if mask is None:
        mask = np.zeros((h, w), dtype=bool)
        mask[int(cy0) : int(np.ceil(cy1)), int(cx0) : int(np.ceil(cx1))] = True
        mask &= depth_m > 0
    side = max(x1 - x0, y1 - y0) * (1 + 2 * CROP_MARGIN) + 4
    mx, my = (x0 + x1) / 2, (y0 + y1) / 2
    sx0, sy0 = round(mx - side / 2), round(my - side / 2)
    n = round(side)
    patch_rgb = _window(rgb, sx0, sy0, n, 0)
    patch_depth = _window(depth_m, sx0, sy0, n, 0)
    patch_mask = _window(mask.astype(bool), sx0, sy0, n, False) & (patch_depth > 0)
    on = patch_depth[patch_mask]
    if on.size == 0:
        raise PerceptionError(f"empty crop: box {[round(v, 1) for v in (x0, y0, x1, y1)]} holds no object "
                           "pixels with a depth reading")
    z = float(np.median(on))
    size = ((x1 - x0) * z / intrinsics.fx, (y1 - y0) * z / intrinsics.fy)
    return ObjectCrop(rgb=patch_rgb, depth_m=patch_depth.astype(np.float32), mask=patch_mask,
                      box_xyxy=(x0, y0, x1, y1), size_m=size)


def _window(image: np.ndarray, x0: int, y0: int, n: int, fill: object) -> np.ndarray:
    """An n x n window of `image` at (x0, y0), padded with `fill` outside the image."""
    h, w = image.shape[:2]
    out = np.full((n, n, *image.shape[2:]), fill, dtype=image.dtype)
    ax0, ay0, ax1, ay1 = max(0, x0), max(0, y0), min(w, x0 + n), min(h, y0 + n)
    if ax1 > ax0 and ay1 > ay0:
        out[ay0 - y0 : ay1 - y0, ax0 - x0 : ax1 - x0] = image[ay0:ay1, ax0:ax1]
    return out


def crop_tensor(crop: ObjectCrop, *, size: int = CROP_SIZE) -> tuple[np.ndarray, np.ndarray]:
    """Network input of one crop: ((CROP_CHANNELS, size, size) float32, (N_SCALARS,) float32)."""
    rgb = cv2.resize(crop.rgb, (size, size), interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0
    depth = cv2.resize(crop.depth_m, (size, size), interpolation=cv2.INTER_NEAREST)
    mask_small = cv2.resize(crop.mask.astype(np.uint8), (size, size), interpolation=cv2.INTER_NEAREST)
    keep = cv2.dilate(mask_small, np.ones((3, 3), np.uint8)).astype(bool)
    on = crop.depth_m[crop.mask]
    z = float(np.median(on)) if on.size else 0.0
    rel = np.clip((depth - z) / DEPTH_SCALE_M, -1.0, 1.0)
    rel = np.where(keep & (depth > 0), rel, 0.0)
    rgb = np.where(keep[..., None], rgb - 0.5, 0.0)
    channels = np.concatenate([rgb.transpose(2, 0, 1), rel[None], mask_small[None].astype(np.float32)])
    scalars = np.log(np.maximum(np.asarray(crop.size_m, dtype=np.float32), 1e-3) / 0.1)
    return channels.astype(np.float32), scalars.astype(np.float32)


def stack_crops(crops: Sequence[ObjectCrop], *, size: int = CROP_SIZE) -> tuple[np.ndarray, np.ndarray]:
    """Batch of network inputs: ((N, C, size, size), (N, N_SCALARS)) float32."""
    if not crops:
        return (np.zeros((0, CROP_CHANNELS, size, size), np.float32), np.zeros((0, N_SCALARS), np.float32))
    pairs = [crop_tensor(c, size=size) for c in crops]
    return np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs])
