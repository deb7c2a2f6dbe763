"""Box conversions and overlaps.

Inside the model boxes are normalised ``cxcywh`` in [0, 1] (as DETR); at the
API they are pixel ``xyxy``. ``(W, H)`` is the size of the image the pixel
boxes belong to.
"""

from __future__ import annotations

import numpy as np
import torch


def cxcywh_to_xyxy(boxes: torch.Tensor) -> torch.Tensor:
    """(..., 4) cxcywh -> (..., 4) xyxy, same units."""
    cx, cy, w, h = boxes.unbind(-1)
    return torch.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], dim=-1)


def xyxy_to_cxcywh(boxes: torch.Tensor) -> torch.Tensor:
    """(..., 4) xyxy -> (..., 4) cxcywh, same units."""
    x0, y0, x1, y1 = boxes.unbind(-1)
    return torch.stack([(x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0], dim=-1)


def normalise_xyxy(boxes_px: np.ndarray, width: int, height: int) -> np.ndarray:
    """(N, 4) pixel xyxy -> (N, 4) float32 normalised cxcywh, clipped to the image."""
    scale = np.array([width, height, width, height], dtype=np.float32)
    xyxy = np.clip(boxes_px.astype(np.float32) / scale, 0.0, 1.0)
    out = np.empty_like(xyxy)
    out[:, 0] = (xyxy[:, 0] + xyxy[:, 2]) / 2
    out[:, 1] = (xyxy[:, 1] + xyxy[:, 3]) / 2
    out[:, 2] = np.maximum(xyxy[:, 2] - xyxy[:, 0], 1e-4)
    out[:, 3] = np.maximum(xyxy[:, 3] - xyxy[:, 1], 1e-4)
    return out


def denormalise_cxcywh(boxes: torch.Tensor, width: int, height: int) -> np.ndarray:
    """(N, 4) normalised cxcywh -> (N, 4) float32 pixel xyxy."""
    xyxy = cxcywh_to_xyxy(boxes.float()).clamp(0.0, 1.0)
    scale = torch.tensor([width, height, width, height], dtype=torch.float32)
    return (xyxy * scale).numpy().astype(np.float32)


def box_area(boxes: torch.Tensor) -> torch.Tensor:
    return (boxes[..., 2] - boxes[..., 0]).clamp(min=0) * (boxes[..., 3] - boxes[..., 1]).clamp(min=0)


def box_iou(a: torch.Tensor, b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Pairwise IoU and union of (N, 4) and (M, 4) xyxy boxes -> (N, M) each."""
    lt = torch.max(a[:, None, :2], b[None, :, :2])
    rb = torch.min(a[:, None, 2:], b[None, :, 2:])
    inter = (rb - lt).clamp(min=0).prod(-1)
    union = box_area(a)[:, None] + box_area(b)[None, :] - inter
    return inter / union.clamp(min=1e-9), union


def generalized_box_iou(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Pairwise GIoU of (N, 4) and (M, 4) xyxy boxes -> (N, M)."""
    iou, union = box_iou(a, b)
    lt = torch.min(a[:, None, :2], b[None, :, :2])
    rb = torch.max(a[:, None, 2:], b[None, :, 2:])
    hull = (rb - lt).clamp(min=0).prod(-1)
    return iou - (hull - union) / hull.clamp(min=1e-9)


def iou_xyxy_np(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pairwise plain IoU of (N, 4) and (M, 4) pixel xyxy arrays -> (N, M) float32."""
    iou, _ = box_iou(torch.as_tensor(a, dtype=torch.float32), torch.as_tensor(b, dtype=torch.float32))
    return iou.numpy()
