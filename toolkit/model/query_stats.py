"""What a proposal looks like in plain numbers: its colour, its depth and its size.

The queries of I-MDETR start from pooled backbone features, which an
ImageNet network at stride 16 keeps little colour in, and from the box alone,
which says nothing of how far away (so how big) the object is. With
`IMDETRConfig.query_stats` they also start from these statistics: what a
person reads off the image directly. They are computed from the RGB-D input the network gets
(no simulator truth): an 8 x 8 grid of samples inside each box, of the
half-resolution RGB and depth; the object's depth is the median of the
valid samples of the box's central 4 x 4; its pixels are the samples within
`CORE_DEPTH_M` of that depth (the table and whatever stands behind or in front
are further off).

`query_stats` -> (B, Q, STATS_DIM): mean RGB and RGB spread of the object's
samples (each /255), the share of samples that are the object's, its depth
(/ 3 m), box width and height times depth (a size in metres up to the
camera's focal length), and the box (cx, cy, w, h, normalised).
"""

from __future__ import annotations

import torch
from torch.nn import functional as F

GRID = 8
CORE_DEPTH_M = 0.04
DEPTH_SCALE_M = 3.0
STATS_DIM = 14


def box_samples(image: torch.Tensor, boxes: torch.Tensor, grid: int, mode: str) -> torch.Tensor:
    """(B, C, H, W) sampled on a grid x grid lattice inside each (B, Q, 4) normalised cxcywh box,
    in the image's dtype -> (B, Q, C, grid^2). `imdetr.roi_pool` averages these samples."""
    b, q = boxes.shape[:2]
    steps = (torch.arange(grid, dtype=boxes.dtype, device=boxes.device) + 0.5) / grid - 0.5
    cx, cy, w, h = boxes.unbind(-1)
    xs = (cx[..., None] + steps * w[..., None])[:, :, None, :].expand(b, q, grid, grid)
    ys = (cy[..., None] + steps * h[..., None])[:, :, :, None].expand(b, q, grid, grid)
    lattice = (torch.stack([xs, ys], dim=-1) * 2 - 1).reshape(b, q * grid, grid, 2).to(image.dtype)
    sampled = F.grid_sample(image, lattice, mode=mode, align_corners=False)
    return sampled.reshape(b, image.shape[1], q, grid * grid).transpose(1, 2)


def query_stats(rgb_half: torch.Tensor, depth_half: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
    """Colour, depth and size statistics of every query box (see the module docstring).

    rgb_half: (B, 3, h, w) pixel values 0..255; depth_half: (B, 1, h, w) metres, 0 = no reading;
    boxes: (B, Q, 4) normalised cxcywh -> (B, Q, STATS_DIM) float32.
    """
    rgb = box_samples(rgb_half.float(), boxes, GRID, "bilinear") / 255.0  # (B, Q, 3, G^2)
    depth = box_samples(depth_half.float(), boxes, GRID, "nearest")[:, :, 0]  # (B, Q, G^2)
    valid = depth > 0
    centre = torch.zeros(GRID, GRID, dtype=torch.bool)
    centre[GRID // 4 : GRID - GRID // 4, GRID // 4 : GRID - GRID // 4] = True
    central = torch.where(valid & centre.flatten(), depth, torch.nan)
    object_depth = torch.nan_to_num(central.nanmedian(dim=-1).values, nan=0.0)  # (B, Q)
    core = valid & ((depth - object_depth[..., None]).abs() < CORE_DEPTH_M)
    weight = core.float()[:, :, None]
    count = weight.sum(-1).clamp(min=1.0)
    mean = (rgb * weight).sum(-1) / count
    spread = (((rgb - mean[..., None]) ** 2 * weight).sum(-1) / count).sqrt()
    share = core.float().mean(-1, keepdim=True)
    z = object_depth[..., None]
    size = boxes[..., 2:] * z
    return torch.cat([mean, spread, share, z / DEPTH_SCALE_M, size, boxes.float()], dim=-1)


__all__ = ["STATS_DIM", "box_samples", "query_stats"]
