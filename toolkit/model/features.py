"""Per-sample features of the pretrained encoders, their cache, and batch collation.

With the backbone and MiniLM frozen, their outputs depend only on the image
(and depth) bytes and the text, so they are cached: images by a SHA-1 of
rgb + depth bytes + input size, texts by the string. The cache lives in
memory, and optionally on disk as one safetensors file per image.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from toolkit.model.imdetr import IMDETRModel, ModelInputs
from toolkit.model.precision import autocast
from toolkit.model.preprocess import depth_tensor, image_tensor
from toolkit.model.text_encoder import CharSpan, TokenizedText

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ImageFeatures:
    """rgb_s16 (112, h, w), rgb_s32 (320, h', w'), depth_half (1, H/2, W/2); rgb_half (3, H/2, W/2)
    pixel values, kept only for a network that reads them (`IMDETRConfig.query_stats`)."""

    rgb_s16: torch.Tensor
    rgb_s32: torch.Tensor
    depth_half: torch.Tensor
    rgb_half: torch.Tensor | None = None


@dataclass(frozen=True)
class TextFeatures:
    """hidden (L, 384) MiniLM states; char_spans per token (None = special); truncated."""

    hidden: torch.Tensor
    char_spans: tuple[CharSpan, ...]
    truncated: bool


def image_key(rgb: np.ndarray, depth_m: np.ndarray, input_hw: tuple[int, int]) -> str:
    """Content hash of an image + depth pair at an input size."""
    digest = hashlib.sha1(usedforsecurity=False)
    digest.update(repr((rgb.shape, depth_m.shape, input_hw)).encode())
    digest.update(np.ascontiguousarray(rgb).data)
    digest.update(np.ascontiguousarray(depth_m, dtype=np.float32).data)
    return digest.hexdigest()


class FeatureCache:
    """Cache of `ImageFeatures` by key and `TextFeatures` by text.

    Tensors are kept as float16 to halve memory (~157 KB per 320x240 input image).
    ``cache_dir`` (optional) persists image features across runs.
    """

    def __init__(self, cache_dir: Path | None = None) -> None:
        self.images: dict[str, ImageFeatures] = {}
        self.texts: dict[str, TextFeatures] = {}
        self.cache_dir = cache_dir
        if cache_dir is not None:
            cache_dir.mkdir(parents=True, exist_ok=True)

    def get_image(self, key: str) -> ImageFeatures | None:
        if key in self.images:
            return self.images[key]
        if self.cache_dir is not None and (self.cache_dir / f"{key}.safetensors").exists():
            from safetensors.torch import load_file

            t = load_file(str(self.cache_dir / f"{key}.safetensors"))
            feats = ImageFeatures(t["rgb_s16"], t["rgb_s32"], t["depth_half"], t.get("rgb_half"))
            self.images[key] = feats
            return feats
        return None

    def put_image(self, key: str, feats: ImageFeatures) -> ImageFeatures:
        fields = _fields(feats).items()
        half = ImageFeatures(**{k: v.detach().to(torch.float16).contiguous() for k, v in fields})
        self.images[key] = half
        if self.cache_dir is not None:
            from safetensors.torch import save_file

            save_file(_fields(half), str(self.cache_dir / f"{key}.safetensors"))
        return half


def _fields(feats: ImageFeatures) -> dict[str, torch.Tensor]:
    named = {"rgb_s16": feats.rgb_s16, "rgb_s32": feats.rgb_s32, "depth_half": feats.depth_half,
             "rgb_half": feats.rgb_half}
    return {k: v for k, v in named.items() if v is not None}


def compute_image_features(
    model: IMDETRModel,
    rgbs: Sequence[np.ndarray],
    depths: Sequence[np.ndarray],
    *,
    precision: str,
    backbone: nn.Module | None = None,
) -> list[ImageFeatures]:
    """Run the RGB backbone on checked (H, W, 3) uint8 images and resize depths.

    ``backbone``: the network to run instead of ``model.backbone`` (e.g. its
    `RGBBackbone.fused_for_inference` copy, or that copy traced).
    """
    hw = model.config.input_hw
    images = torch.stack([image_tensor(rgb, hw) for rgb in rgbs])
    with autocast(precision):
        s16, s32 = (backbone or model.backbone)(images)
    rgb_half = F.avg_pool2d(images, 2) if model.config.query_stats else None
    return [
        ImageFeatures(
            s16[i].float(), s32[i].float(), depth_tensor(depth, hw), None if rgb_half is None else rgb_half[i]
        )
        for i, depth in enumerate(depths)
    ]


def compute_text_features(model: IMDETRModel, texts: Sequence[str], *, precision: str) -> list[TextFeatures]:
    """Tokenize and run MiniLM on non-empty texts."""
    encoder = model.text_encoder
    tokens: TokenizedText = encoder.tokenize(list(texts))
    with autocast(precision):
        hidden = encoder.encode_hidden(tokens).float()
    out = []
    for i, spans in enumerate(tokens.char_spans):
        out.append(TextFeatures(hidden[i, : len(spans)], spans, tokens.truncated[i]))
    return out


def cached_text_features(
    model: IMDETRModel,
    texts: Sequence[str],
    cache: FeatureCache,
    *,
    precision: str,
    batch_size: int = 64,
) -> list[TextFeatures]:
    """Text features from the cache, computing the missing ones in batches."""
    missing = sorted({t for t in texts if t not in cache.texts})
    for start in range(0, len(missing), batch_size):
        chunk = missing[start : start + batch_size]
        with torch.no_grad():
            for text, feats in zip(
                chunk, compute_text_features(model, chunk, precision=precision), strict=True
            ):
                cache.texts[text] = TextFeatures(
                    feats.hidden.to(torch.float16), feats.char_spans, feats.truncated
                )
    return [cache.texts[t] for t in texts]


def collate(
    images: Sequence[ImageFeatures],
    texts: Sequence[TextFeatures],
    proposals: Sequence[np.ndarray],
    num_queries: int,
) -> ModelInputs:
    """Pad a batch. proposals: per sample (N_i, 4) normalised cxcywh, N_i <= num_queries.

    Text is padded to the longest text, queries to the most proposals in the
    batch (at least 1), or to ``num_queries`` when no proposals are used
    (pass empty arrays and learned mode ignores them).
    """
    b = len(images)
    max_len = max(len(t.char_spans) for t in texts)
    hidden = torch.zeros(b, max_len, texts[0].hidden.shape[-1])
    text_pad = torch.ones(b, max_len, dtype=torch.bool)
    for i, t in enumerate(texts):
        n = len(t.char_spans)
        hidden[i, :n] = t.hidden.float()
        text_pad[i, :n] = False
    n_q = max(1, min(num_queries, max(len(p) for p in proposals)))
    boxes = torch.full((b, n_q, 4), 0.5)
    query_pad = torch.ones(b, n_q, dtype=torch.bool)
    for i, p in enumerate(proposals):
        n = min(len(p), n_q)
        boxes[i, :n] = torch.from_numpy(p[:n])
        query_pad[i, :n] = False
    return ModelInputs(
        rgb_s16=torch.stack([f.rgb_s16 for f in images]).float(),
        rgb_s32=torch.stack([f.rgb_s32 for f in images]).float(),
        depth_half=torch.stack([f.depth_half for f in images]).float(),
        text_hidden=hidden,
        text_pad=text_pad,
        proposals=boxes,
        query_pad=query_pad,
        rgb_half=_stacked_rgb_half(images),
    )


def _stacked_rgb_half(images: Sequence[ImageFeatures]) -> torch.Tensor | None:
    halves = [f.rgb_half for f in images]
    if any(h is None for h in halves):
        return None
    return torch.stack([h for h in halves if h is not None]).float()


def learned_query_inputs(inputs: ModelInputs, num_queries: int) -> ModelInputs:
    """Replace the proposal queries by ``num_queries`` unpadded learned-query slots."""
    b = inputs.text_pad.shape[0]
    return dataclasses.replace(
        inputs,
        proposals=torch.full((b, num_queries, 4), 0.5),
        query_pad=torch.zeros(b, num_queries, dtype=torch.bool),
    )
