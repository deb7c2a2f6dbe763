"""Frozen, validated configs for the I-MDETR model and its training run.

Both round-trip through plain dicts (`to_dict` / `from_dict`), which is how
checkpoints store them as JSON.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Literal, TypeVar

from toolkit.errors import ModelError

QueryMode = Literal["proposals", "learned"]
Precision = Literal["auto", "bf16", "fp32"]
_T = TypeVar("_T")


@dataclass(frozen=True)
class LossWeights:
    """Loss weights; MDETR's defaults plus the I-MDETR heads.

    ce: soft-token prediction; l1 / giou: boxes; align: contrastive alignment;
    eos: weight of the no-object slot inside ce; bio: token BIO tags;
    cls: instruction class; query_type: per-query entity type (auxiliary).
    """

    ce: float = 1.0
    l1: float = 5.0
    giou: float = 2.0
    align: float = 1.0
    eos: float = 0.1
    bio: float = 1.0
    cls: float = 1.0
    query_type: float = 0.5


@dataclass(frozen=True)
class IMDETRConfig:
    """Architecture of I-MDETR.

    input_hw: (H, W) pixels the image is resized to (any input size is accepted).
    d_model: transformer width; n_heads, enc_layers, dec_layers, ffn_dim, dropout.
    num_queries: queries per image; in ``proposals`` mode at most this many
        proposals are used (the first ones given), in ``learned`` mode exactly
        this many learned queries.
    query_mode: ``proposals`` (query i starts from proposal i, fixed max-IoU
        target assignment) or ``learned`` (DETR queries, Hungarian matching).
    max_text_tokens: token limit including [CLS]/[SEP]; longer texts are
        truncated (never above the tokenizer's own limit, 512 for MiniLM).
    freeze_backbone / freeze_text: keep the pretrained EfficientNet-Lite0 /
        MiniLM weights fixed (their features can then be cached).
    align_dim, temperature: contrastive alignment space (MDETR: 64, 0.07).
    max_depth_m: depth is clipped to [0, max_depth_m] before the depth branch.
    class_from_sentence: the class head also reads MiniLM's mean-pooled
        sentence embedding (the space MiniLM was trained in, where paraphrases
        lie close), not only the cross-modal [CLS] token; checkpoints from
        before this option have it off.
    role_head: a head that gives every phrase of a pick-and-place
        instruction its role, src or dst (`heads.RoleHead`, trained by
        `toolkit.model.roles` on a frozen network); checkpoints without it
        have it off.
    query_stats: proposal queries also start from their box's colour, depth and size
        statistics (`toolkit.model.query_stats`), beside the pooled features and the box;
        checkpoints without it have it off.
    """

    input_hw: tuple[int, int] = (240, 320)
    d_model: int = 128
    n_heads: int = 4
    enc_layers: int = 3
    dec_layers: int = 3
    ffn_dim: int = 256
    dropout: float = 0.1
    num_queries: int = 16
    query_mode: QueryMode = "proposals"
    max_text_tokens: int = 512
    freeze_backbone: bool = True
    freeze_text: bool = True
    align_dim: int = 64
    temperature: float = 0.07
    max_depth_m: float = 3.0
    class_from_sentence: bool = True
    role_head: bool = False
    query_stats: bool = False
    losses: LossWeights = LossWeights()

    def __post_init__(self) -> None:
        h, w = self.input_hw
        if h < 32 or w < 32 or h % 16 or w % 16:
            raise ModelError(f"input_hw must be multiples of 16 and >= 32, got {self.input_hw}")
        if self.d_model % self.n_heads:
            raise ModelError(f"d_model {self.d_model} not divisible by n_heads {self.n_heads}")
        if self.query_mode not in ("proposals", "learned"):
            raise ModelError(f"query_mode must be 'proposals' or 'learned', got {self.query_mode!r}")
        if not 4 <= self.max_text_tokens <= 512:
            raise ModelError(f"max_text_tokens must be in [4, 512], got {self.max_text_tokens}")
        if self.num_queries < 1 or self.enc_layers < 1 or self.dec_layers < 1:
            raise ModelError("num_queries, enc_layers and dec_layers must be >= 1")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> IMDETRConfig:
        data = dict(data)
        data.setdefault("class_from_sentence", False)  # saved before the option existed
        data["input_hw"] = tuple(data.get("input_hw", cls.input_hw))
        data["losses"] = _build(LossWeights, data.get("losses", {}))
        return _build(cls, data)


@dataclass(frozen=True)
class TrainConfig:
    """A training run.

    epochs, batch_size, lr, weight_decay, grad_clip: optimiser settings (AdamW);
    the learning rate warms up linearly over ``warmup_steps``, then decays (cosine) to 5%.
    lr_backbone: learning rate of unfrozen pretrained parts.
    precision: ``auto`` uses bf16 autocast where the CPU has AMX or
        AVX512-BF16, else fp32.
    num_threads: torch intra-op threads (0 = leave torch's default).
    cache_features: cache frozen backbone/text features in memory per content hash.
    cache_dir: optional folder to persist that cache (one safetensors file per image).
    text_augment: share of training samples, drawn afresh each epoch, whose
        text gets 1-2 stray words inserted outside its phrases
        (`toolkit.model.augment`); 0 = off.
    """

    model: IMDETRConfig = IMDETRConfig()
    epochs: int = 10
    batch_size: int = 16
    lr: float = 3e-4
    lr_backbone: float = 1e-5
    weight_decay: float = 1e-4
    grad_clip: float = 0.1
    warmup_steps: int = 100
    precision: Precision = "auto"
    num_threads: int = 0
    cache_features: bool = True
    cache_dir: str | None = None
    text_augment: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.text_augment <= 1.0:
            raise ModelError(f"text_augment must be in [0, 1], got {self.text_augment}")
        if self.epochs < 1 or self.batch_size < 1:
            raise ModelError(f"epochs and batch_size must be >= 1, got {self.epochs}, {self.batch_size}")
        if self.precision not in ("auto", "bf16", "fp32"):
            raise ModelError(f"precision must be auto, bf16 or fp32, got {self.precision!r}")
        if self.lr <= 0:
            raise ModelError(f"lr must be > 0, got {self.lr}")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        data = dict(data)
        data["model"] = IMDETRConfig.from_dict(data.get("model", {}))
        return _build(cls, data)


def _build(cls: type[_T], data: dict[str, Any]) -> _T:
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - names)
    if unknown:
        raise ModelError(f"unknown {cls.__name__} keys: {', '.join(unknown)}")
    return cls(**data)
