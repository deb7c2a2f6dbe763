"""The crop embedding net and its ArcFace training head.

EmbeddingNet: (N, CROP_CHANNELS, 64, 64) crops plus (N, N_SCALARS) size
features -> (N, embed_dim) L2-normalised embeddings. A strided stem
(64 -> 32 px, because full-resolution convolutions dominate the CPU cost),
three conv stages (32 -> 16 -> 8 -> 4 px), global average pooling, the size
features concatenated, and a linear projection; about 0.6M parameters.

ArcFaceHead (Deng et al. 2019): cosine logits against one learned unit
vector per identity, with an additive angular margin `margin_rad` on the
true class, scaled by `scale`; used only in training.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from toolkit.perception.crops import CROP_CHANNELS, N_SCALARS


@dataclass(frozen=True)
class NetConfig:
    """Architecture of EmbeddingNet (saved with the checkpoint)."""

    widths: tuple[int, int, int, int] = (32, 64, 128, 256)
    embed_dim: int = 128
    in_channels: int = CROP_CHANNELS
    n_scalars: int = N_SCALARS

    def to_dict(self) -> dict[str, object]:
        return {"widths": list(self.widths), "embed_dim": self.embed_dim,
                "in_channels": self.in_channels, "n_scalars": self.n_scalars}

    @classmethod
    def from_dict(cls, raw: dict[str, object]) -> NetConfig:
        w = [int(v) for v in raw["widths"]]  # type: ignore[attr-defined]
        return cls(widths=(w[0], w[1], w[2], w[3]), embed_dim=int(raw["embed_dim"]),  # type: ignore[call-overload]
                   in_channels=int(raw["in_channels"]), n_scalars=int(raw["n_scalars"]))  # type: ignore[call-overload]


def _conv(c_in: int, c_out: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(c_in, c_out, 3, stride=stride, padding=1, bias=False),
                         nn.BatchNorm2d(c_out),
                         nn.ReLU(inplace=True))


class EmbeddingNet(nn.Module):
    def __init__(self, config: NetConfig = NetConfig()) -> None:
        super().__init__()
        w1, w2, w3, w4 = config.widths
        self.config = config
        self.features = nn.Sequential(
            _conv(config.in_channels, w1, stride=2), _conv(w1, w1), nn.MaxPool2d(2),
            _conv(w1, w2), _conv(w2, w2), nn.MaxPool2d(2),
            _conv(w2, w3), _conv(w3, w3), nn.MaxPool2d(2),
            _conv(w3, w4),
        )
        self.project = nn.Linear(w4 + config.n_scalars, config.embed_dim)
        self.norm = nn.BatchNorm1d(config.embed_dim)

    def forward(self, crops: torch.Tensor, scalars: torch.Tensor) -> torch.Tensor:
        pooled = self.features(crops).mean(dim=(2, 3))
        z = self.norm(self.project(torch.cat([pooled, scalars.to(pooled.dtype)], dim=1)))
        return F.normalize(z.float(), dim=1)


class ArcFaceHead(nn.Module):
    def __init__(self, embed_dim: int, n_classes: int, *, scale: float = 16.0,
                 margin_rad: float = 0.3) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.randn(n_classes, embed_dim) * 0.05)
        self.scale, self.margin = scale, margin_rad

    def forward(self, embeddings: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
        """Margin-adjusted scaled logits (N, n_classes) for cross-entropy."""
        cos = embeddings @ F.normalize(self.weight, dim=1).T
        cos = cos.clamp(-1 + 1e-6, 1 - 1e-6)
        true = cos.gather(1, labels[:, None])
        theta = torch.acos(true)
        # Past pi - m the margin would wrap the angle around; fall back to a linear penalty there.
        with_margin = torch.where(theta + self.margin < math.pi, torch.cos(theta + self.margin),
                                  true - self.margin * math.sin(self.margin))
        logits = cos.scatter(1, labels[:, None], with_margin)
        return logits * self.scale

    def logits(self, embeddings: torch.Tensor) -> torch.Tensor:
        """Plain cosine logits (no margin), for identification accuracy."""
        return embeddings @ F.normalize(self.weight, dim=1).T
