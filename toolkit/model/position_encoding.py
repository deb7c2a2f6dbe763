"""Sine position encodings (DETR) for image tokens and query boxes."""

from __future__ import annotations

import math

import torch


def sine_position_2d(height: int, width: int, d_model: int, *, temperature: float = 10000.0) -> torch.Tensor:
    """DETR's normalised 2D sine encoding of an (height, width) grid -> (height*width, d_model).

    Half the channels encode y, half x; rows are in raster order (y major).
    """
    if d_model % 4:
        raise ValueError(f"d_model must be divisible by 4, got {d_model}")
    n_feats = d_model // 2
    y = (torch.arange(height, dtype=torch.float32) + 0.5) / height * 2 * math.pi
    x = (torch.arange(width, dtype=torch.float32) + 0.5) / width * 2 * math.pi
    dim_t = temperature ** (2 * (torch.arange(n_feats) // 2) / n_feats)
    pos_y = y[:, None] / dim_t  # (H, F)
    pos_x = x[:, None] / dim_t  # (W, F)
    pos_y = torch.stack([pos_y[:, 0::2].sin(), pos_y[:, 1::2].cos()], dim=2).flatten(1)
    pos_x = torch.stack([pos_x[:, 0::2].sin(), pos_x[:, 1::2].cos()], dim=2).flatten(1)
    grid = torch.cat(
        [
            pos_y[:, None, :].expand(height, width, n_feats),
            pos_x[None, :, :].expand(height, width, n_feats),
        ],
        dim=2,
    )
    return grid.reshape(height * width, d_model)


def sine_position_boxes(boxes: torch.Tensor, d_model: int, *, temperature: float = 10000.0) -> torch.Tensor:
    """Sine encoding of normalised cxcywh boxes (..., 4) -> (..., d_model)."""
    if d_model % 8:
        raise ValueError(f"d_model must be divisible by 8, got {d_model}")
    n_feats = d_model // 4
    dim_t = temperature ** (2 * (torch.arange(n_feats, device=boxes.device) // 2) / n_feats)
    pos = boxes[..., :, None] * 2 * math.pi / dim_t  # (..., 4, F)
    pos = torch.stack([pos[..., 0::2].sin(), pos[..., 1::2].cos()], dim=-1).flatten(-2)
    return pos.flatten(-2)
