"""Input checks and resizing for I-MDETR.

The image is resized (bilinear, antialiased, aspect ratio not kept) to the
configured input size; boxes are normalised by the original image size, so
mapping them back is a plain rescale. Depth: NaN, +-inf and negative values
are treated as 0 = no reading.
"""

from __future__ import annotations

import logging

import numpy as np
import torch
from torch.nn import functional as F

from toolkit.errors import ModelError
from toolkit.model.boxes import normalise_xyxy

log = logging.getLogger(__name__)

MIN_IMAGE_SIDE = 16


class InputShapeError(ModelError):
    """An image, depth map or proposal array has the wrong shape or type."""

    def __init__(self, what: str, expected: str, got: object) -> None:
        super().__init__(f"{what}: expected {expected}, got {got}")


def check_rgb(rgb: object) -> np.ndarray:
    """Check an (H, W, 3) uint8 image; returns it as a contiguous array."""
    if not isinstance(rgb, np.ndarray):
        raise InputShapeError("rgb", "a numpy array (H, W, 3) uint8", type(rgb).__name__)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise InputShapeError("rgb", "shape (H, W, 3)", rgb.shape)
    if rgb.dtype != np.uint8:
        raise InputShapeError("rgb", "dtype uint8", rgb.dtype)
    if min(rgb.shape[:2]) < MIN_IMAGE_SIDE:
        raise InputShapeError("rgb", f"both sides >= {MIN_IMAGE_SIDE} px", rgb.shape)
    return np.ascontiguousarray(rgb)


def check_depth(depth_m: object, image_hw: tuple[int, int]) -> np.ndarray:
    """Check a depth map of the image's size: (H, W) or (H, W, 1), metres.

    Returns (H, W) float32 with NaN, inf and negative values set to 0 (no reading).
    """
    if not isinstance(depth_m, np.ndarray):
        raise InputShapeError("depth_m", "a numpy array (H, W) float32", type(depth_m).__name__)
    depth = depth_m[..., 0] if depth_m.ndim == 3 and depth_m.shape[2] == 1 else depth_m
    if depth.shape != image_hw:
        raise InputShapeError("depth_m", f"shape {image_hw} (the image's H, W)", depth_m.shape)
    if not np.issubdtype(depth.dtype, np.floating) and not np.issubdtype(depth.dtype, np.integer):
        raise InputShapeError("depth_m", "a numeric dtype", depth.dtype)
    depth = depth.astype(np.float32)
    bad = ~np.isfinite(depth) | (depth < 0)
    if bad.any():
        depth = np.where(bad, np.float32(0.0), depth)
    return depth


def check_proposals(proposals_xyxy: object, width: int, height: int, max_count: int) -> np.ndarray:
    """Check (N, 4) pixel xyxy proposals -> (min(N, max_count), 4) normalised cxcywh.

    Boxes are clipped to the image; those with no area left are dropped.
    Only the first ``max_count`` are kept (the proposal function's order).
    """
    return checked_proposals(proposals_xyxy, width, height, max_count)[0]


def checked_proposals(
    proposals_xyxy: object, width: int, height: int, max_count: int
) -> tuple[np.ndarray, np.ndarray]:
    """`check_proposals` and, for each kept box, its index in the input (int64): query k of the
    model stands for input proposal ``indices[k]``."""
    boxes = np.asarray(proposals_xyxy, dtype=np.float32)
    if boxes.size == 0:
        return np.zeros((0, 4), dtype=np.float32), np.zeros((0,), dtype=np.int64)
    if boxes.ndim != 2 or boxes.shape[1] != 4:
        raise InputShapeError("proposals_xyxy", "shape (N, 4) pixel xyxy", boxes.shape)
    if not np.isfinite(boxes).all():
        raise ModelError("proposals_xyxy: contains NaN or inf")
    clipped = np.clip(boxes, 0, [width, height, width, height])
    keep = (clipped[:, 2] - clipped[:, 0] >= 1) & (clipped[:, 3] - clipped[:, 1] >= 1)
    if not keep.all():
        log.debug("dropped %d proposals with no area inside the image", int((~keep).sum()))
    indices = np.flatnonzero(keep)[:max_count]
    if keep.sum() > max_count:
        log.debug("using the first %d of %d proposals", max_count, int(keep.sum()))
    return normalise_xyxy(clipped[indices], width, height), indices.astype(np.int64)


def image_tensor(rgb: np.ndarray, input_hw: tuple[int, int]) -> torch.Tensor:
    """(H, W, 3) uint8 -> (3, h, w) float32 pixel values 0..255 at the input size.

    Resized on the uint8 pixels, whose (N, H, W, C) layout torch's vectorised
    antialiased kernel reads directly: ~4x faster than resizing floats, and
    at most ~1 grey level from it (integer rounding).
    """
    x = torch.from_numpy(rgb).permute(2, 0, 1)[None]
    if tuple(x.shape[-2:]) != input_hw:
        x = F.interpolate(x, size=input_hw, mode="bilinear", antialias=True, align_corners=False)
    return x[0].float()


def depth_tensor(depth_m: np.ndarray, input_hw: tuple[int, int]) -> torch.Tensor:
    """(H, W) metres -> (1, h/2, w/2) at half the input size (nearest, keeps 0 holes sharp)."""
    half = (input_hw[0] // 2, input_hw[1] // 2)
    x = torch.from_numpy(depth_m)[None, None]
    return F.interpolate(x, size=half, mode="nearest")[0]
