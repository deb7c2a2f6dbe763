"""Cross-modal transformer (MDETR): encoder over [image tokens; text tokens], decoder over queries.

Post-norm layers as DETR; position embeddings are added to queries and keys
in every attention. Text tokens get a zero position embedding (MDETR).
Masks are key-padding masks, True = padding. Dropout applies to residual
branches only, not to attention weights: on CPU, sampling masks for the
(S x S) attention maps cost a third of a training step.
"""

from __future__ import annotations

import torch
from torch import nn


def _with_pos(x: torch.Tensor, pos: torch.Tensor | None) -> torch.Tensor:
    return x if pos is None else x + pos


class _FeedForward(nn.Module):
    def __init__(self, d_model: int, ffn_dim: int, dropout: float) -> None:
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(d_model, ffn_dim), nn.ReLU(), nn.Dropout(dropout), nn.Linear(ffn_dim, d_model)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out: torch.Tensor = self.net(x)
        return out


class EncoderLayer(nn.Module):
    def __init__(self, d_model: int, n_heads: int, ffn_dim: int, dropout: float) -> None:
        super().__init__()
        self.attn = nn.MultiheadAttention(d_model, n_heads, batch_first=True)
        self.ffn = _FeedForward(d_model, ffn_dim, dropout)
        self.norm1 = nn.LayerNorm(d_model)
        self.norm2 = nn.LayerNorm(d_model)
        self.drop = nn.Dropout(dropout)

    def forward(self, src: torch.Tensor, pos: torch.Tensor, pad_mask: torch.Tensor) -> torch.Tensor:
        qk = _with_pos(src, pos)
        attended = self.attn(qk, qk, src, key_padding_mask=pad_mask, need_weights=False)[0]
        src = self.norm1(src + self.drop(attended))
        return self.norm2(src + self.drop(self.ffn(src)))


class DecoderLayer(nn.Module):
    def __init__(self, d_model: int, n_heads: int, ffn_dim: int, dropout: float) -> None:
        super().__init__()
        self.self_attn = nn.MultiheadAttention(d_model, n_heads, batch_first=True)
        self.cross_attn = nn.MultiheadAttention(d_model, n_heads, batch_first=True)
        self.ffn = _FeedForward(d_model, ffn_dim, dropout)
        self.norms = nn.ModuleList([nn.LayerNorm(d_model) for _ in range(3)])
        self.drop = nn.Dropout(dropout)

    def forward(
        self,
        tgt: torch.Tensor,
        query_pos: torch.Tensor,
        query_pad: torch.Tensor,
        memory: torch.Tensor,
        memory_pos: torch.Tensor,
        memory_pad: torch.Tensor,
    ) -> torch.Tensor:
        qk = tgt + query_pos
        attended = self.self_attn(qk, qk, tgt, key_padding_mask=query_pad, need_weights=False)[0]
        tgt = self.norms[0](tgt + self.drop(attended))
        attended = self.cross_attn(
            tgt + query_pos,
            memory + memory_pos,
            memory,
            key_padding_mask=memory_pad,
            need_weights=False,
        )[0]
        tgt = self.norms[1](tgt + self.drop(attended))
        return self.norms[2](tgt + self.drop(self.ffn(tgt)))


class CrossModalTransformer(nn.Module):
    """Encoder + decoder.

    encode(src (B, S, d), pos (B, S, d), pad (B, S)) -> memory (B, S, d).
    decode(tgt (B, Q, d), query_pos (B, Q, d), query_pad (B, Q), memory, memory_pos,
        memory_pad) -> (B, Q, d), layer-normed.
    """

    def __init__(
        self,
        *,
        d_model: int,
        n_heads: int,
        enc_layers: int,
        dec_layers: int,
        ffn_dim: int,
        dropout: float,
    ) -> None:
        super().__init__()
        self.encoder = nn.ModuleList(
            [EncoderLayer(d_model, n_heads, ffn_dim, dropout) for _ in range(enc_layers)]
        )
        self.decoder = nn.ModuleList(
            [DecoderLayer(d_model, n_heads, ffn_dim, dropout) for _ in range(dec_layers)]
        )
        self.decoder_norm = nn.LayerNorm(d_model)

    def encode(self, src: torch.Tensor, pos: torch.Tensor, pad: torch.Tensor) -> torch.Tensor:
        for layer in self.encoder:
            src = layer(src, pos, pad)
        return src

    def decode(
        self,
        tgt: torch.Tensor,
        query_pos: torch.Tensor,
        query_pad: torch.Tensor,
        memory: torch.Tensor,
        memory_pos: torch.Tensor,
        memory_pad: torch.Tensor,
    ) -> torch.Tensor:
        # A fully padded query row (image with no proposal) would make self-attention
        # softmax over nothing; unmask one key there, its outputs are ignored anyway.
        safe_pad = query_pad.clone()
        safe_pad[query_pad.all(dim=1), 0] = False
        for layer in self.decoder:
            tgt = layer(tgt, query_pos, safe_pad, memory, memory_pos, memory_pad)
        out: torch.Tensor = self.decoder_norm(tgt)
        return out
