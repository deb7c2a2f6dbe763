"""Loss terms, matching, and the learned-query mode."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
import torch

from toolkit.model.config import IMDETRConfig, TrainConfig
from toolkit.model.hungarian import match_hungarian
from toolkit.model.imdetr import build_model
from toolkit.model.losses import compute_losses, match_queries
from toolkit.model.records import GroundingSample
from toolkit.model.sample_index import index_samples
from toolkit.model.targets import assign_by_proposal_iou
from toolkit.model.train import _inputs, _targets, train_step

LOSS_KEYS = {
    "loss",
    "loss_ce",
    "loss_bbox",
    "loss_giou",
    "loss_align",
    "loss_bio",
    "loss_class",
    "loss_query_type",
}


def test_proposal_assignment_takes_highest_iou_once() -> None:
    proposals = torch.tensor([[0.2, 0.2, 0.2, 0.2], [0.7, 0.7, 0.2, 0.2], [0.22, 0.2, 0.2, 0.2]])
    boxes = torch.tensor([[0.21, 0.2, 0.2, 0.2], [0.9, 0.1, 0.05, 0.05]])
    q, o = assign_by_proposal_iou(proposals, boxes)
    assert q.tolist() == [0] or q.tolist() == [2]
    assert o.tolist() == [0]  # the second box overlaps no proposal


def test_hungarian_prefers_matching_boxes_and_tokens() -> None:
    logits = torch.full((3, 5), -5.0)
    logits[0, 1] = 5.0
    logits[2, 3] = 5.0
    pred_boxes = torch.tensor([[0.2, 0.2, 0.1, 0.1], [0.5, 0.5, 0.1, 0.1], [0.8, 0.8, 0.1, 0.1]])
    maps = torch.tensor([[0.0, 0.0, 0.0, 1.0], [0.0, 1.0, 0.0, 0.0]])
    boxes = torch.tensor([[0.8, 0.8, 0.1, 0.1], [0.2, 0.2, 0.1, 0.1]])
    q, o = match_hungarian(logits, pred_boxes, maps, boxes, IMDETRConfig().losses)
    assert dict(zip(o.tolist(), q.tolist(), strict=True)) == {0: 2, 1: 0}


def _batch(model, samples):  # type: ignore[no-untyped-def]
    from toolkit.model.features import FeatureCache

    cache = FeatureCache()
    items = index_samples(samples, model, cache)
    inputs, _ = _inputs(model, items, cache, "fp32")
    return inputs, _targets(model, items)


def test_every_term_is_named_and_finite(
    sample_factory: Callable[[int, int], list[GroundingSample]], tiny_train_config: TrainConfig
) -> None:
    torch.manual_seed(0)
    model = build_model(tiny_train_config.model)
    inputs, targets = _batch(model, sample_factory(3, 2))
    outputs = model(inputs)
    losses = compute_losses(
        outputs, targets, match_queries(outputs, targets, model.config, inputs.proposals), model.config
    )
    assert set(losses) == LOSS_KEYS
    assert all(torch.isfinite(v) for v in losses.values())
    assert losses["loss_bbox"] > 0


def test_learned_queries_train_with_hungarian_matching(
    sample_factory: Callable[[int, int], list[GroundingSample]], tiny_train_config: TrainConfig
) -> None:
    torch.manual_seed(0)
    config = dataclasses.replace(
        tiny_train_config,
        model=dataclasses.replace(tiny_train_config.model, query_mode="learned", num_queries=6),
    )
    model = build_model(config.model)
    inputs, targets = _batch(model, sample_factory(3, 4))
    assert inputs.proposals.shape[1] == 6 and not inputs.query_pad.any()
    optimizer = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-3)
    for group in optimizer.param_groups:
        group["base_lr"] = 1e-3
    first = train_step(model, optimizer, inputs, targets, precision="fp32", grad_clip=0.1)
    for _ in range(5):
        last = train_step(model, optimizer, inputs, targets, precision="fp32", grad_clip=0.1)
    assert set(first) == LOSS_KEYS and np.isfinite(last["loss"])
    assert last["loss"] < first["loss"]
