"""Prediction heads of I-MDETR.

All heads output float32 logits/boxes whatever the autocast dtype, so losses
and masking (-1e4 fill) stay stable under bf16.
"""

from __future__ import annotations

import itertools

import torch
from torch import nn
from torch.nn import functional as F

from toolkit.model.records import BIO_TAGS, ENTITY_TYPES, INSTRUCTION_CLASSES

MASKED_LOGIT = -1e4


class MLP(nn.Module):
    """Plain MLP with ReLU between ``num_layers`` linear layers (DETR)."""

    def __init__(self, d_in: int, d_hidden: int, d_out: int, num_layers: int) -> None:
        super().__init__()
        dims = [d_in] + [d_hidden] * (num_layers - 1) + [d_out]
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in itertools.pairwise(dims))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for i, layer in enumerate(self.layers):
            x = layer(x)
            if i < len(self.layers) - 1:
                x = F.relu(x)
        return x


def inverse_sigmoid(x: torch.Tensor, eps: float = 1e-4) -> torch.Tensor:
    x = x.clamp(eps, 1 - eps)
    return torch.log(x / (1 - x))


class BoxHead(nn.Module):
    """Queries (B, Q, d) -> boxes (B, Q, 4) normalised cxcywh.

    With reference boxes (proposals mode) the head predicts a delta in
    inverse-sigmoid space, initialised to zero so that training starts from
    the proposal; without, it predicts absolute boxes.
    """

    def __init__(self, d_model: int) -> None:
        super().__init__()
        self.mlp = MLP(d_model, d_model, 4, 3)
        last = self.mlp.layers[-1]
        assert isinstance(last, nn.Linear)
        nn.init.zeros_(last.weight)
        nn.init.zeros_(last.bias)

    def forward(self, queries: torch.Tensor, reference: torch.Tensor | None) -> torch.Tensor:
        delta = self.mlp(queries).float()
        if reference is None:
            return delta.sigmoid()
        return (inverse_sigmoid(reference.float()) + delta).sigmoid()


class SoftTokenHead(nn.Module):
    """MDETR's soft-token prediction: query -> logits over token positions + no-object.

    forward(queries (B, Q, d), text_pad (B, L) True = pad) -> (B, Q, L + 1) with
    the last index the no-object slot; padded positions are masked.
    """

    def __init__(self, d_model: int, max_tokens: int) -> None:
        super().__init__()
        self.linear = nn.Linear(d_model, max_tokens + 1)

    def forward(self, queries: torch.Tensor, text_pad: torch.Tensor) -> torch.Tensor:
        logits = self.linear(queries).float()
        num_tokens = text_pad.shape[1]
        tokens = logits[..., :num_tokens].masked_fill(text_pad[:, None, :], MASKED_LOGIT)
        return torch.cat([tokens, logits[..., -1:]], dim=-1)


class ContrastiveProjection(nn.Module):
    """Project queries and tokens to the L2-normalised alignment space (MDETR, 64-d)."""

    def __init__(self, d_model: int, align_dim: int) -> None:
        super().__init__()
        self.query_proj = nn.Linear(d_model, align_dim)
        self.token_proj = nn.Linear(d_model, align_dim)

    def forward(self, queries: torch.Tensor, tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        q = F.normalize(self.query_proj(queries).float(), dim=-1)
        t = F.normalize(self.token_proj(tokens).float(), dim=-1)
        return q, t


class TextHeads(nn.Module):
    """Per-token BIO tags (len(BIO_TAGS) = 9) and the instruction class from [CLS].

    forward(text_tokens (B, L, d), sentence (B, sentence_dim) or None)
    -> (bio_logits (B, L, 9), class_logits (B, 3)). With ``sentence_dim`` the
    class head reads [CLS] concatenated with a projection of ``sentence``.
    """

    def __init__(self, d_model: int, sentence_dim: int = 0) -> None:
        super().__init__()
        self.bio = MLP(d_model, d_model, len(BIO_TAGS), 2)
        self.sentence = nn.Linear(sentence_dim, d_model) if sentence_dim else None
        width = 2 * d_model if sentence_dim else d_model
        self.cls = MLP(width, d_model, len(INSTRUCTION_CLASSES), 2)

    def forward(
        self, text_tokens: torch.Tensor, sentence: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        pooled = text_tokens[:, 0]
        if self.sentence is not None:
            if sentence is None:
                raise ValueError("this class head needs the sentence embedding")
            pooled = torch.cat([pooled, self.sentence(sentence.to(pooled.dtype))], dim=-1)
        return self.bio(text_tokens).float(), self.cls(pooled).float()


class RoleHead(nn.Module):
    """The role of every token of a pick-and-place instruction: logit of dst (vs src), (B, L).

    forward(text_tokens (B, L, d) cross-modal encoder output, text_hidden (B, L, 384) MiniLM
    states, text_pad (B, L) True = padding) -> (B, L) float32. Each token reads its own two
    streams and the mean of the `context` tokens on either side of it (zeros past the text's
    ends): a name's role is in the words around it ("put Ian *on* Юлий", "Юлий *needs* Ian"),
    which the encoder, trained to type names but not to role them, does not put into the name's
    own token. A phrase's role is the sigmoid of the mean of its tokens' logits
    (`toolkit.model.roles`): "dst" at 0.5 and above.
    """

    def __init__(self, d_model: int, hidden_dim: int, context: int = 3) -> None:
        super().__init__()
        self.context = context
        self.mlp = MLP(3 * (d_model + hidden_dim), d_model, 1, 2)

    def token_features(
        self, text_tokens: torch.Tensor, text_hidden: torch.Tensor, text_pad: torch.Tensor
    ) -> torch.Tensor:
        """(B, L, 3 x (d + 384)): each token, then the mean of the tokens before and after it."""
        joined = torch.cat([text_tokens.float(), text_hidden.float()], dim=-1)
        keep = (~text_pad).float()[..., None]
        joined = joined * keep
        k, length = self.context, joined.shape[1]
        sums = F.pad(joined.cumsum(1), (0, 0, 1, 0))  # sums[:, i] = sum of tokens < i
        counts = F.pad(keep.cumsum(1), (0, 0, 1, 0))
        idx = torch.arange(length, device=joined.device)
        lo, hi = (idx - k).clamp(min=0), (idx + k + 1).clamp(max=length)
        before = (sums[:, idx] - sums[:, lo]) / (counts[:, idx] - counts[:, lo]).clamp(min=1)
        after = (sums[:, hi] - sums[:, idx + 1]) / (counts[:, hi] - counts[:, idx + 1]).clamp(min=1)
        return torch.cat([joined, before, after], dim=-1)

    def forward(
        self, text_tokens: torch.Tensor, text_hidden: torch.Tensor, text_pad: torch.Tensor
    ) -> torch.Tensor:
        out: torch.Tensor = self.mlp(self.token_features(text_tokens, text_hidden, text_pad)).squeeze(-1)
        return out.float()


class QueryTypeHead(nn.Module):
    """Auxiliary entity type per query: (B, Q, d) -> (B, Q, len(ENTITY_TYPES) + 1), last = none."""

    def __init__(self, d_model: int) -> None:
        super().__init__()
        self.linear = nn.Linear(d_model, len(ENTITY_TYPES) + 1)

    def forward(self, queries: torch.Tensor) -> torch.Tensor:
        out: torch.Tensor = self.linear(queries).float()
        return out
