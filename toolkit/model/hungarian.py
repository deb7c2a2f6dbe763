"""Hungarian matching of learned queries to target objects (DETR/MDETR, ``query_mode='learned'``).

Cost = ce * (-soft-token probability mass on the object's tokens)
     + l1 * L1(cxcywh) + giou * (-GIoU), solved by scipy's linear_sum_assignment.
"""

from __future__ import annotations

import torch
from scipy.optimize import linear_sum_assignment

from toolkit.model.boxes import cxcywh_to_xyxy, generalized_box_iou
from toolkit.model.config import LossWeights


@torch.no_grad()
def match_hungarian(
    pred_logits: torch.Tensor,
    pred_boxes: torch.Tensor,
    token_maps: torch.Tensor,
    boxes: torch.Tensor,
    weights: LossWeights,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Match one image's queries to its objects.

    pred_logits (Q, L + 1) soft-token logits; pred_boxes (Q, 4) cxcywh;
    token_maps (M, L) 0/1; boxes (M, 4) cxcywh -> (query_idx (K,), object_idx (K,)), K = min(Q, M).
    """
    if len(boxes) == 0:
        empty = torch.zeros(0, dtype=torch.int64)
        return empty, empty
    prob = pred_logits.softmax(-1)[:, :-1]  # (Q, L)
    maps = token_maps / token_maps.sum(-1, keepdim=True).clamp(min=1)
    cost_ce = -(prob @ maps.T)
    cost_l1 = torch.cdist(pred_boxes, boxes, p=1)
    cost_giou = -generalized_box_iou(cxcywh_to_xyxy(pred_boxes), cxcywh_to_xyxy(boxes))
    cost = weights.ce * cost_ce + weights.l1 * cost_l1 + weights.giou * cost_giou
    rows, cols = linear_sum_assignment(cost.float().numpy())
    return torch.as_tensor(rows, dtype=torch.int64), torch.as_tensor(cols, dtype=torch.int64)
