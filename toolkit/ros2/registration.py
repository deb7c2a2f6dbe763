"""Depth registered to the colour camera: every depth pixel moved to where the colour camera sees it.

A RealSense's depth camera has its own intrinsics and sits a few centimetres
from the colour camera. The toolkit's observation is one pinhole for both
(the models read colour and depth pixel for pixel), so depth from a separate
camera is back-projected with the depth intrinsics, moved by
`color_from_depth` (the static transform between the two optical frames),
projected with the colour intrinsics and kept where nearest (a z-buffer:
the nearer surface hides the farther one). Colour pixels no depth pixel
lands on stay 0 (no reading), as in the RealSense driver's own alignment.
"""

from __future__ import annotations

import numpy as np

from toolkit.sim.cameras import Intrinsics


def register_depth(
    depth_m: np.ndarray,
    depth_intrinsics: Intrinsics,
    color_intrinsics: Intrinsics,
    color_from_depth: np.ndarray,
) -> np.ndarray:
    """(H_c, W_c) float32 metres along the colour camera's axis from (H_d, W_d) depth in the depth camera.

    Intrinsics have pixel centres at +0.5; `color_from_depth` is a 4x4 between the optical frames
    (OpenCV axes), metres. 0 stays 0 (no reading).
    """
    d = depth_intrinsics
    v, u = np.nonzero(depth_m > 0)
    z = depth_m[v, u].astype(np.float64)
    c = color_intrinsics
    # Each depth pixel covers the colour pixels between its two projected corners (pixel edges u, u + 1),
    # as the RealSense driver aligns it: a coarser depth camera still fills the colour image.
    corners = []
    for du in (0.0, 1.0):
        points = np.stack([(u + du - d.cx) / d.fx * z, (v + du - d.cy) / d.fy * z, z])
        moved = color_from_depth[:3, :3] @ points + color_from_depth[:3, 3:4]
        with np.errstate(divide="ignore", invalid="ignore"):
            corners.append((moved[0] / moved[2] * c.fx + c.cx, moved[1] / moved[2] * c.fy + c.cy, moved[2]))
    (u0, v0, z0), (u1, v1, _) = corners
    keep = (z0 > 0) & np.isfinite(u0) & np.isfinite(u1)
    # The colour pixels whose centres (k + 0.5) lie in the footprint [a, b): k from ceil(a - 0.5) up to
    # ceil(b - 0.5); at least the one pixel under the footprint.
    left = np.ceil(np.minimum(u0, u1)[keep] - 0.5).astype(np.int64)
    right = np.maximum(np.ceil(np.maximum(u0, u1)[keep] - 0.5).astype(np.int64), left + 1)
    top = np.ceil(np.minimum(v0, v1)[keep] - 0.5).astype(np.int64)
    bottom = np.maximum(np.ceil(np.maximum(v0, v1)[keep] - 0.5).astype(np.int64), top + 1)
    zc = z0[keep]
    out = np.full(c.width * c.height, np.inf)
    span_u = int((right - left).max(initial=1))
    span_v = int((bottom - top).max(initial=1))
    for dv in range(span_v):
        for du in range(span_u):
            x, y = left + du, top + dv
            inside = (x < right) & (y < bottom) & (x >= 0) & (x < c.width) & (y >= 0) & (y < c.height)
            np.minimum.at(out, y[inside] * c.width + x[inside], zc[inside])
    out[~np.isfinite(out)] = 0.0
    return out.reshape(c.height, c.width).astype(np.float32)
