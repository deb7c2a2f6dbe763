"""I-MDETR losses, every term by name.

Keys of the returned dict: ``loss_ce`` (soft-token, no-object slot weighted
by ``eos``), ``loss_bbox`` (L1 on normalised cxcywh), ``loss_giou``,
``loss_align`` (MDETR contrastive alignment), ``loss_bio`` (token BIO CE),
``loss_class`` (instruction class CE), ``loss_query_type`` (per-query
entity type CE, auxiliary), and ``loss`` (the weighted sum).
Box terms are normalised by the number of matched objects in the batch.
"""

from __future__ import annotations

import torch
from torch.nn import functional as F

from toolkit.model.boxes import cxcywh_to_xyxy, generalized_box_iou
from toolkit.model.config import IMDETRConfig
from toolkit.model.hungarian import match_hungarian
from toolkit.model.records import ENTITY_TYPES
from toolkit.model.spans import IGNORE_INDEX
from toolkit.model.targets import SampleTargets, assign_by_proposal_iou

Match = tuple[torch.Tensor, torch.Tensor]


def match_queries(
    outputs: dict[str, torch.Tensor],
    targets: list[SampleTargets],
    config: IMDETRConfig,
    proposals: torch.Tensor,
) -> list[Match]:
    """Query -> object matches per image: fixed max-IoU (proposals) or Hungarian (learned)."""
    matches = []
    for i, t in enumerate(targets):
        n_tok = t.token_maps.shape[1]
        if config.query_mode == "learned":
            logits = torch.cat([outputs["pred_logits"][i, :, :n_tok], outputs["pred_logits"][i, :, -1:]], -1)
            matches.append(
                match_hungarian(logits, outputs["pred_boxes"][i], t.token_maps, t.boxes, config.losses)
            )
        else:
            valid = int((~outputs["query_pad"][i]).sum())
            matches.append(assign_by_proposal_iou(proposals[i, :valid], t.boxes))
    return matches


def _padded_token_maps(
    targets: list[SampleTargets], matches: list[Match], q: int, length: int
) -> torch.Tensor:
    """(B, Q, L) 0/1 positive token map per query (zeros for unmatched)."""
    maps = torch.zeros(len(targets), q, length)
    for i, (t, (qi, oi)) in enumerate(zip(targets, matches, strict=True)):
        if len(qi):
            maps[i, qi, : t.token_maps.shape[1]] = t.token_maps[oi]
    return maps


def soft_token_loss(
    logits: torch.Tensor, maps: torch.Tensor, query_pad: torch.Tensor, eos: float
) -> torch.Tensor:
    """Soft cross-entropy over token positions + no-object; returns the batch sum."""
    matched = maps.sum(-1) > 0
    target = torch.cat([maps, (~matched).float()[..., None]], dim=-1)
    target = target / target.sum(-1, keepdim=True)
    ce = -(target * logits.log_softmax(-1)).sum(-1)
    weight = torch.where(matched, 1.0, eos) * (~query_pad).float()
    return (ce * weight).sum()


def contrastive_align_loss(
    proj_q: torch.Tensor,
    proj_t: torch.Tensor,
    maps: torch.Tensor,
    text_pad: torch.Tensor,
    temperature: float,
) -> torch.Tensor:
    """MDETR's symmetric alignment loss between queries and tokens (mean over positives' rows)."""
    logits = proj_q @ proj_t.transpose(1, 2) / temperature  # (B, Q, L)
    logits = logits.masked_fill(text_pad[:, None, :], -1e4)
    positive = maps > 0
    pos_logits = logits.masked_fill(~positive, -1e4)
    q_rows = positive.any(-1)
    t_cols = positive.any(1)
    loss_q = (logits.logsumexp(-1) - pos_logits.logsumexp(-1))[q_rows]
    loss_t = (logits.logsumexp(1) - pos_logits.logsumexp(1))[t_cols]
    if len(loss_q) == 0:
        return logits.sum() * 0.0
    return (loss_q.mean() + loss_t.mean()) / 2


def box_losses(
    pred_boxes: torch.Tensor, targets: list[SampleTargets], matches: list[Match]
) -> tuple[torch.Tensor, torch.Tensor]:
    """Sums of L1 and (1 - GIoU) over matched queries."""
    src = [pred_boxes[i, qi] for i, (qi, _) in enumerate(matches)]
    tgt = [t.boxes[oi] for t, (_, oi) in zip(targets, matches, strict=True)]
    src_boxes, tgt_boxes = torch.cat(src), torch.cat(tgt)
    if len(src_boxes) == 0:
        zero = pred_boxes.sum() * 0.0
        return zero, zero
    l1 = F.l1_loss(src_boxes, tgt_boxes, reduction="sum")
    giou = torch.diag(generalized_box_iou(cxcywh_to_xyxy(src_boxes), cxcywh_to_xyxy(tgt_boxes)))
    return l1, (1 - giou).sum()


def query_type_loss(
    logits: torch.Tensor,
    targets: list[SampleTargets],
    matches: list[Match],
    query_pad: torch.Tensor,
) -> torch.Tensor:
    labels = torch.full(query_pad.shape, len(ENTITY_TYPES), dtype=torch.int64)
    for i, (t, (qi, oi)) in enumerate(zip(targets, matches, strict=True)):
        labels[i, qi] = t.types[oi]
    labels[query_pad] = IGNORE_INDEX
    return _cross_entropy(logits.flatten(0, 1), labels.flatten())


def _cross_entropy(logits: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """Mean CE over labels that are not IGNORE_INDEX; 0 (with grad) when there are none."""
    if not (labels != IGNORE_INDEX).any():
        return logits.sum() * 0.0
    return F.cross_entropy(logits, labels, ignore_index=IGNORE_INDEX)


def compute_losses(
    outputs: dict[str, torch.Tensor],
    targets: list[SampleTargets],
    matches: list[Match],
    config: IMDETRConfig,
) -> dict[str, torch.Tensor]:
    """All loss terms (see module docstring) for a batch of outputs (`IMDETRModel.forward` keys)."""
    w = config.losses
    query_pad, text_pad = outputs["query_pad"], outputs["text_pad"]
    b, q = query_pad.shape
    length = text_pad.shape[1]
    maps = _padded_token_maps(targets, matches, q, length)
    num_boxes = max(1.0, float(sum(len(qi) for qi, _ in matches)))
    bio = torch.full((b, length), IGNORE_INDEX, dtype=torch.int64)
    for i, t in enumerate(targets):
        bio[i, : len(t.bio)] = t.bio
    l1, giou = box_losses(outputs["pred_boxes"], targets, matches)
    terms = {
        "loss_ce": soft_token_loss(outputs["pred_logits"], maps, query_pad, w.eos) / num_boxes,
        "loss_bbox": l1 / num_boxes,
        "loss_giou": giou / num_boxes,
        "loss_align": contrastive_align_loss(
            outputs["proj_queries"], outputs["proj_tokens"], maps, text_pad, config.temperature
        ),
        "loss_bio": _cross_entropy(outputs["bio_logits"].flatten(0, 1), bio.flatten()),
        "loss_class": F.cross_entropy(outputs["class_logits"], torch.tensor([t.class_idx for t in targets])),
        "loss_query_type": query_type_loss(outputs["query_type_logits"], targets, matches, query_pad),
    }
    weight = {
        "loss_ce": w.ce,
        "loss_bbox": w.l1,
        "loss_giou": w.giou,
        "loss_align": w.align,
        "loss_bio": w.bio,
        "loss_class": w.cls,
        "loss_query_type": w.query_type,
    }
    terms["loss"] = sum((weight[k] * v for k, v in terms.items()), torch.zeros(()))
    return terms
