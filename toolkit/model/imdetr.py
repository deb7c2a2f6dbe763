"""The I-MDETR network: features in, MDETR-style outputs (+ entity types, class) out.

The pretrained parts (`RGBBackbone`, MiniLM inside `TextEncoder`) run in
`features.py`, so that frozen features can be cached; `IMDETRModel.forward`
takes their outputs as a `ModelInputs`.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import TypeVar

import torch
from torch import nn
from torch.nn import functional as F

from toolkit.errors import ModelError
from toolkit.model.backbone import RGB_S16_CHANNELS, RGB_S32_CHANNELS, DepthBranch, RGBBackbone
from toolkit.model.config import IMDETRConfig
from toolkit.model.heads import (
    MLP,
    BoxHead,
    ContrastiveProjection,
    QueryTypeHead,
    RoleHead,
    SoftTokenHead,
    TextHeads,
)
from toolkit.model.position_encoding import sine_position_2d, sine_position_boxes
from toolkit.model.query_stats import STATS_DIM, box_samples, query_stats
from toolkit.model.text_encoder import TEXT_HIDDEN_DIM, TextEncoder
from toolkit.model.transformer import CrossModalTransformer

_ROI_GRID = 4  # sample points per side when pooling a proposal's features


@dataclass(frozen=True)
class ModelInputs:
    """One padded batch for `IMDETRModel.forward`.

    rgb_s16: (B, 112, h, w) EfficientNet stride-16 features.
    rgb_s32: (B, 320, h', w') stride-32 features.
    depth_half: (B, 1, H/2, W/2) depth in metres at half the input size, 0 = no reading.
    text_hidden: (B, L, 384) MiniLM hidden states.
    text_pad: (B, L) bool, True = padding token.
    proposals: (B, Q, 4) normalised cxcywh query boxes (zeros where padded;
        ignored in ``learned`` mode).
    query_pad: (B, Q) bool, True = padding query.
    rgb_half: (B, 3, H/2, W/2) pixel values 0..255 at half the input size; needed only by a
        network with ``config.query_stats``.
    """

    rgb_s16: torch.Tensor
    rgb_s32: torch.Tensor
    depth_half: torch.Tensor
    text_hidden: torch.Tensor
    text_pad: torch.Tensor
    proposals: torch.Tensor
    query_pad: torch.Tensor
    rgb_half: torch.Tensor | None = None


@dataclass(frozen=True)
class Encoded:
    """What `IMDETRModel.encode` made of a batch: ``memory`` (B, n_img + L, d), the image
    tokens first, with its positions ``pos``, and the decoder's starting queries (content,
    positions, and the proposal boxes they refine, None for learned queries)."""

    memory: torch.Tensor
    pos: torch.Tensor
    n_img: int
    queries: torch.Tensor
    query_pos: torch.Tensor
    reference: torch.Tensor | None

    @property
    def text_memory(self) -> torch.Tensor:
        """(B, L, d) the encoder's text tokens: all the text-side heads read."""
        return self.memory[:, self.n_img :]


Batch = TypeVar("Batch", ModelInputs, Encoded)


def batch_row(batch: Batch, k: int) -> Batch:
    """Sample k of a `ModelInputs` or an `Encoded`, as a batch of one (other fields kept)."""
    rows = {f.name: getattr(batch, f.name)[k : k + 1] for f in fields(batch)
            if isinstance(getattr(batch, f.name), torch.Tensor)}
    return replace(batch, **rows)


def roi_pool(feature_map: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
    """Average of bilinear samples on a 4x4 grid inside each box.

    feature_map: (B, d, h, w); boxes: (B, Q, 4) normalised cxcywh -> (B, Q, d).
    """
    return box_samples(feature_map, boxes, _ROI_GRID, "bilinear").mean(-1)


def sentence_embedding(hidden: torch.Tensor, pad: torch.Tensor) -> torch.Tensor:
    """MiniLM's sentence embedding as sentence-transformers makes it: mean over tokens, L2-normalised."""
    keep = (~pad).to(hidden.dtype)[..., None]
    mean = (hidden * keep).sum(1) / keep.sum(1).clamp(min=1.0)
    return F.normalize(mean.float(), dim=-1)


class IMDETRModel(nn.Module):
    """I-MDETR. Holds the pretrained encoders too (`backbone`, `text_encoder`).

    forward(inputs) returns a dict:
        pred_boxes (B, Q, 4) normalised cxcywh;
        pred_logits (B, Q, L + 1) soft-token logits, last = no-object;
        proj_queries (B, Q, 64), proj_tokens (B, L, 64) L2-normalised;
        bio_logits (B, L, 9) over `BIO_TAGS`; class_logits (B, 3);
        query_type_logits (B, Q, 5) over `ENTITY_TYPES` + none;
        query_pad (B, Q), text_pad (B, L) bool, True = padding;
        text_memory (B, L, d): the cross-modal encoder's text tokens;
        role_logits (B, L): logit of dst per token, with ``config.role_head``.
    """

    def __init__(self, config: IMDETRConfig) -> None:
        super().__init__()
        d = config.d_model
        self.config = config
        self.backbone = RGBBackbone(freeze=config.freeze_backbone)
        self.text_encoder = TextEncoder(
            d_model=d,
            max_tokens=config.max_text_tokens,
            freeze=config.freeze_text,
            dropout=config.dropout,
        )
        self.depth_branch = DepthBranch(d_model=d, max_depth_m=config.max_depth_m)
        self.image_proj = nn.Conv2d(RGB_S16_CHANNELS + RGB_S32_CHANNELS, d, 1)
        self.image_norm = nn.GroupNorm(8, d)
        self.transformer = CrossModalTransformer(
            d_model=d,
            n_heads=config.n_heads,
            enc_layers=config.enc_layers,
            dec_layers=config.dec_layers,
            ffn_dim=config.ffn_dim,
            dropout=config.dropout,
        )
        self.box_embed = MLP(4, d, d, 2)
        self.box_pos = nn.Linear(d, d)
        self.stats_embed = MLP(STATS_DIM, d, d, 2) if config.query_stats else None
        self.query_embed = nn.Embedding(config.num_queries, d)
        self.box_head = BoxHead(d)
        self.soft_token_head = SoftTokenHead(d, self.text_encoder.max_tokens)
        self.align = ContrastiveProjection(d, config.align_dim)
        self.text_heads = TextHeads(d, TEXT_HIDDEN_DIM if config.class_from_sentence else 0)
        self.query_type_head = QueryTypeHead(d)
        self.role_head = RoleHead(d, TEXT_HIDDEN_DIM) if config.role_head else None
        assert TEXT_HIDDEN_DIM == 384

    def _image_tokens(self, inputs: ModelInputs) -> tuple[torch.Tensor, int, int]:
        s16 = inputs.rgb_s16
        h, w = s16.shape[-2:]
        s32 = F.interpolate(inputs.rgb_s32.to(s16.dtype), size=(h, w), mode="nearest")
        feats = self.image_proj(torch.cat([s16, s32], dim=1))
        depth = self.depth_branch(inputs.depth_half)
        depth = F.interpolate(depth, size=(h, w), mode="nearest") if depth.shape[-2:] != (h, w) else depth
        feats = self.image_norm(feats + depth)
        return feats.flatten(2).transpose(1, 2), h, w

    def _queries(
        self, inputs: ModelInputs, image_memory: torch.Tensor, h: int, w: int
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        b = image_memory.shape[0]
        if self.config.query_mode == "learned":
            pos = self.query_embed.weight[None].expand(b, -1, -1)
            return torch.zeros_like(pos), pos, None
        boxes = inputs.proposals
        fmap = image_memory.transpose(1, 2).reshape(b, -1, h, w)
        content = roi_pool(fmap, boxes) + self.box_embed(boxes)
        if self.stats_embed is not None:
            content = content + self.stats_embed(self._stats(inputs))
        pos = self.box_pos(sine_position_boxes(boxes, self.config.d_model))
        return content, pos, boxes

    def _stats(self, inputs: ModelInputs) -> torch.Tensor:
        if inputs.rgb_half is None:
            raise ModelError("this network reads its proposals' statistics: it needs the half-size RGB input")
        return query_stats(inputs.rgb_half, inputs.depth_half, inputs.proposals)

    def forward(self, inputs: ModelInputs) -> dict[str, torch.Tensor]:
        return self.decode(inputs, self.encode(inputs))

    def encode(self, inputs: ModelInputs) -> Encoded:
        """The cross-modal encoder over image and text tokens, and the queries it starts."""
        image, h, w = self._image_tokens(inputs)
        text = self.text_encoder.resize(inputs.text_hidden.to(image.dtype))
        b, n_img = image.shape[:2]
        img_pos = sine_position_2d(h, w, self.config.d_model).to(image)[None].expand(b, -1, -1)
        pos = torch.cat([img_pos, torch.zeros_like(text)], dim=1)
        pad = torch.cat([torch.zeros(b, n_img, dtype=torch.bool), inputs.text_pad], dim=1)
        memory = self.transformer.encode(torch.cat([image, text], dim=1), pos, pad)
        tgt, query_pos, reference = self._queries(inputs, memory[:, :n_img], h, w)
        return Encoded(memory, pos, n_img, tgt, query_pos, reference)

    def decode(
        self, inputs: ModelInputs, encoded: Encoded, text_pad: torch.Tensor | None = None
    ) -> dict[str, torch.Tensor]:
        """The decoder and every head over `encoded`. ``text_pad`` (B, L), True = hidden, hides
        text tokens from the decoder and the query heads beyond the inputs' padding (the
        spatial-relation step reads a phrase's head alone this way); the text heads always
        see the whole text."""
        text_pad = inputs.text_pad if text_pad is None else text_pad
        b, n_img = encoded.memory.shape[0], encoded.n_img
        pad = torch.cat([torch.zeros(b, n_img, dtype=torch.bool), text_pad], dim=1)
        query_pad = inputs.query_pad
        hs = self.transformer.decode(
            encoded.queries, encoded.query_pos, query_pad, encoded.memory, encoded.pos, pad
        )
        reference = encoded.reference
        text_memory = encoded.text_memory
        proj_q, proj_t = self.align(hs, text_memory)
        sentence = None
        if self.config.class_from_sentence:
            sentence = sentence_embedding(inputs.text_hidden, inputs.text_pad)
        bio_logits, class_logits = self.text_heads(text_memory, sentence)
        extra = {}
        if self.role_head is not None:
            extra["role_logits"] = self.role_head(text_memory, inputs.text_hidden, inputs.text_pad)
        return {
            "pred_boxes": self.box_head(hs, reference),
            "pred_logits": self.soft_token_head(hs, text_pad),
            "proj_queries": proj_q,
            "proj_tokens": proj_t,
            "bio_logits": bio_logits,
            "class_logits": class_logits,
            "query_type_logits": self.query_type_head(hs),
            "query_pad": query_pad,
            "text_pad": text_pad,
            "text_memory": text_memory,
            **extra,
        }

    def pretrained_prefixes(self) -> tuple[str, ...]:
        """State-dict prefixes of frozen pretrained parts (reloaded from the wheels, not saved)."""
        prefixes: list[str] = []
        if self.config.freeze_backbone:
            prefixes.append("backbone.")
        if self.config.freeze_text:
            prefixes.append("text_encoder.model.")
        return tuple(prefixes)


def build_model(config: IMDETRConfig) -> IMDETRModel:
    """Build I-MDETR with the pretrained EfficientNet-Lite0 and MiniLM weights from the wheels."""
    return IMDETRModel(config)


__all__ = ["Encoded", "IMDETRModel", "ModelInputs", "RGBBackbone", "batch_row", "build_model", "roi_pool"]
