"""Encoding a view's images as PNG files and reading them back.

RGB is an 8-bit PNG; depth a 16-bit PNG in millimetres (0 = no reading,
so metres are recovered to 1 mm, up to 65.535 m); the instance mask an
8-bit PNG of labels (object k is k + 1, robot 255, else 0). PNG compression
level 1: the files are a little larger, encoding several times faster.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from toolkit.errors import DatasetError

PNG_LEVEL = 1
_PNG_PARAMS = [cv2.IMWRITE_PNG_COMPRESSION, PNG_LEVEL]
MAX_DEPTH_MM = 65535


def depth_to_mm(depth_m: np.ndarray) -> np.ndarray:
    """(H, W) float metres -> uint16 millimetres, rounded; 0 stays 0, far values saturate."""
    mm = np.rint(np.asarray(depth_m, dtype=np.float64) * 1000.0)
    return np.clip(mm, 0, MAX_DEPTH_MM).astype(np.uint16)


def depth_from_mm(depth_mm: np.ndarray) -> np.ndarray:
    """uint16 millimetres -> (H, W) float32 metres (0 = no reading)."""
    return depth_mm.astype(np.float32) / np.float32(1000.0)


def write_png(path: Path, image: np.ndarray) -> None:
    if not cv2.imwrite(str(path), image, _PNG_PARAMS):
        raise DatasetError(f"cannot write image {path}")


def write_rgb(path: Path, rgb: np.ndarray) -> None:
    write_png(path, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))


def write_depth(path: Path, depth_m: np.ndarray) -> None:
    write_png(path, depth_to_mm(depth_m))


def write_mask(path: Path, mask: np.ndarray) -> None:
    write_png(path, mask.astype(np.uint8, copy=False))


def _read(path: Path, flags: int) -> np.ndarray:
    image = cv2.imread(str(path), flags)
    if image is None:
        raise DatasetError(f"cannot read image {path} (missing or corrupt)")
    return image


def read_rgb(path: Path) -> np.ndarray:
    """(H, W, 3) uint8 RGB."""
    return cv2.cvtColor(_read(path, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def read_depth(path: Path) -> np.ndarray:
    """(H, W) float32 metres."""
    raw = _read(path, cv2.IMREAD_UNCHANGED)
    if raw.dtype != np.uint16 or raw.ndim != 2:
        raise DatasetError(f"{path} is not a 16-bit single-channel depth PNG")
    return depth_from_mm(raw)


def read_mask(path: Path) -> np.ndarray:
    """(H, W) uint8 labels."""
    raw = _read(path, cv2.IMREAD_UNCHANGED)
    if raw.dtype != np.uint8 or raw.ndim != 2:
        raise DatasetError(f"{path} is not an 8-bit single-channel mask PNG")
    return raw
