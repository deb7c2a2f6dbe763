"""One streaming pass over the training samples: check, hash, cache frozen features, keep labels.

A dataset of 20k samples holds ~42 GB of RGB-D arrays, so training never
keeps `GroundingSample`s: `index_samples` reads each sample once (from any
iterable, e.g. a reader that loads images from disk as it goes), checks it,
computes its image key, runs the frozen backbone on images not cached yet
(batched, each distinct image once), and keeps an `IndexedSample`: labels,
key, proposals. Once the pass has moved on, a sample's arrays are free.

With an unfrozen backbone the features change every step, so the checked
RGB-D arrays stay in the record (``pixels``) and the whole dataset must fit
in memory.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Sized
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from toolkit.errors import ModelError
from toolkit.model.features import FeatureCache, compute_image_features, image_key
from toolkit.model.imdetr import IMDETRModel
from toolkit.model.preprocess import check_depth, check_proposals, check_rgb
from toolkit.model.records import GroundingSample, SampleLabels
from toolkit.model.targets import validate_sample

log = logging.getLogger(__name__)

IMAGE_BATCH = 16  # images per backbone call while caching


@dataclass(frozen=True)
class IndexedSample:
    """What training keeps of one `GroundingSample`.

    labels: text, class, phrases, image size.
    key: the image's `FeatureCache` key (`image_key`).
    proposals: (N, 4) float32 normalised cxcywh, N <= num_queries.
    pixels: checked (rgb (H, W, 3) uint8, depth_m (H, W) float32) when the
        backbone is trained, else None (its features are in the cache).
    """

    labels: SampleLabels
    key: str
    proposals: np.ndarray
    pixels: tuple[np.ndarray, np.ndarray] | None = None


class _PendingImages:
    """Distinct uncached images waiting for a batched backbone call."""

    def __init__(self, model: IMDETRModel, cache: FeatureCache) -> None:
        self.model = model
        # fp32 on the folded copy: the same features as the default (fp32) predictor
        # computes, at about the cost of bf16 autocast on the plain backbone, which
        # is 4-6% (relative L2) off them.
        self.backbone = model.backbone.fused_for_inference()
        self.cache = cache
        self.images: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self.computed = 0

    def add(self, key: str, rgb: np.ndarray, depth: np.ndarray) -> None:
        if key in self.images or self.cache.get_image(key) is not None:
            return
        self.images[key] = (rgb, depth)
        if len(self.images) >= IMAGE_BATCH:
            self.flush()

    def flush(self) -> None:
        if not self.images:
            return
        keys = list(self.images)
        pairs = list(self.images.values())
        # Drop the arrays before the backbone runs: only the features stay.
        self.images = {}
        with torch.no_grad():
            feats = compute_image_features(
                self.model,
                [p[0] for p in pairs],
                [p[1] for p in pairs],
                precision="fp32",
                backbone=self.backbone,
            )
        del pairs
        for key, f in zip(keys, feats, strict=True):
            self.cache.put_image(key, f)
        self.computed += len(keys)


def index_sample(
    sample: GroundingSample, *, input_hw: tuple[int, int], num_queries: int
) -> tuple[IndexedSample, np.ndarray, np.ndarray]:
    """Check one sample (ModelError on bad input); returns its record and checked (rgb, depth)."""
    if not isinstance(sample, GroundingSample):
        raise ModelError(f"expected GroundingSample, got {type(sample).__name__}")
    validate_sample(sample)
    rgb = check_rgb(sample.rgb)
    depth = check_depth(sample.depth_m, rgb.shape[:2])
    if not sample.text.strip():
        raise ModelError("training samples need non-empty text")
    props = check_proposals(sample.proposals_xyxy, rgb.shape[1], rgb.shape[0], num_queries)
    record = IndexedSample(SampleLabels.of(sample), image_key(rgb, depth, input_hw), props)
    return record, rgb, depth


def index_samples(
    samples: Iterable[GroundingSample],
    model: IMDETRModel,
    cache: FeatureCache,
    *,
    progress: Any = None,
    description: str = "indexing samples",
) -> list[IndexedSample]:
    """One pass over ``samples``; see the module docstring.

    With ``model.config.freeze_backbone`` every image's features are in
    ``cache`` afterwards (computed in fp32, as the default predictor does)
    and no record holds pixels; otherwise records keep their checked arrays.
    ``progress``: a rich Progress to report to, or None.
    """
    cfg = model.config
    keep_pixels = not cfg.freeze_backbone
    pending = None if keep_pixels else _PendingImages(model, cache)
    total = len(samples) if isinstance(samples, Sized) else None
    task = None if progress is None else progress.add_task(description, total=total, info="")
    records: list[IndexedSample] = []
    for sample in samples:
        record, rgb, depth = index_sample(sample, input_hw=cfg.input_hw, num_queries=cfg.num_queries)
        if keep_pixels:
            record = IndexedSample(record.labels, record.key, record.proposals, (rgb, depth))
        else:
            assert pending is not None
            pending.add(record.key, rgb, depth)
        records.append(record)
        del sample, rgb, depth
        if task is not None:
            progress.advance(task)
    if pending is not None:
        pending.flush()
    log.info(
        "%s: %d samples, %d distinct images, %d backbone passes",
        description,
        len(records),
        len({r.key for r in records}),
        0 if pending is None else pending.computed,
    )
    return records


__all__ = ["IMAGE_BATCH", "IndexedSample", "index_sample", "index_samples"]
