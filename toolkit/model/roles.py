"""The role of every phrase of a pick-and-place instruction (src or dst), and how the role head learns it.

A name says which object, not what to do with it: in "Scoop up Ian and put
it on Юлий" both phrases are names. The role head (`heads.RoleHead`) reads
each token of the cross-modal encoder's text output beside MiniLM's state of
the same token, and the same of the few tokens on either side, and gives a
logit of "dst"; a phrase's role is the sigmoid of the mean of its tokens'
logits, "dst" from 0.5 up (`phrase_role`).

Supervision comes from the data: the generator knows each phrase's object, and
the object is the instruction's src or its dst (`annotated_roles`), for
typed phrases and names alike. Training (`train_roles`) keeps the shipped
network frozen: one pass of it over the training instructions (in eval mode,
exactly as at inference, on RGB-D proposals) caches every instruction's
token features (`text_features.TextSequence`, optionally on disk, so that the
head can be fitted again without the pass), and only the head is fitted on them (AdamW,
binary cross-entropy, each phrase one example). Destination-first word
orders are rare in the generated data (3 of the 94 training templates), so
their phrases weigh more (up to `DST_FIRST_WEIGHT` times, so that both
orders weigh alike): the head is to learn the role from the words, not from
the order. The result is the same checkpoint with the head added; every
other tensor is unchanged.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from torch.nn import functional as F

from toolkit.errors import ModelError
from toolkit.model.text_features import (
    HeadFitConfig,
    TextSequence,
    cached_sequences,
    fit_on_sequences,
    padded,
    save_with_record,
)

if TYPE_CHECKING:
    from toolkit.language.records import Instruction
    from toolkit.model.heads import RoleHead
    from toolkit.model.imdetr import IMDETRModel

log = logging.getLogger(__name__)

ROLES = ("src", "dst")
DST_THRESHOLD = 0.5
# The most a destination-first instruction's phrase may weigh against a source-first one's.
DST_FIRST_WEIGHT = 8.0


def phrase_role(role_logits: torch.Tensor, token_indices: Sequence[int]) -> tuple[str | None, float]:
    """(role, its probability) of a phrase from per-token dst logits (L,); (None, 0.0) without tokens."""
    if not token_indices:
        return None, 0.0
    p_dst = float(torch.sigmoid(role_logits[list(token_indices)].float().mean()))
    return ("dst", p_dst) if p_dst >= DST_THRESHOLD else ("src", 1.0 - p_dst)


def annotated_roles(instruction: Instruction) -> list[tuple[int, int, str, str]]:
    """(start, end, entity_type, role) of each phrase of a pick-and-place instruction whose object is
    its src or its dst; [] for other classes."""
    if instruction.instruction_class != "pick-and-place":
        return []
    out = []
    for span in instruction.spans:
        if span.object_index is None:
            continue
        if span.object_index == instruction.src_index:
            out.append((span.start, span.end, span.entity_type, "src"))
        elif span.object_index == instruction.dst_index:
            out.append((span.start, span.end, span.entity_type, "dst"))
    return out


def destination_first(instruction: Instruction) -> bool:
    """Whether the destination's phrase comes before the source's in the text ("Юлий needs Ian")."""
    roles = {role: start for start, _, _, role in annotated_roles(instruction)}
    return "src" in roles and "dst" in roles and roles["dst"] < roles["src"]


def head_logits(head: RoleHead, sequences: Sequence[TextSequence]) -> torch.Tensor:
    """(N,) dst logits of every phrase of the sequences, in order: the mean over each phrase's
    tokens of the head's token logits, as `phrase_role` takes them at inference."""
    tokens = head(*padded(sequences))
    return torch.stack(
        [tokens[i, list(idx)].mean() for i, s in enumerate(sequences) for idx, _, _ in s.phrases]
    )


def phrase_labels(sequences: Sequence[TextSequence]) -> tuple[torch.Tensor, torch.Tensor]:
    """(roles, weights) of every phrase, in `head_logits` order (see the module docstring for weights)."""
    roles = [role for s in sequences for _, role, _ in s.phrases]
    first = [s.dst_first for s in sequences for _ in s.phrases]
    share = sum(first) / max(1, len(first))
    boost = min(DST_FIRST_WEIGHT, (1 - share) / share) if share else 1.0
    weights = [boost if f else 1.0 for f in first]
    return torch.tensor(roles, dtype=torch.float32), torch.tensor(weights)


def fit_head(
    head: RoleHead, sequences: Sequence[TextSequence], config: HeadFitConfig, *, seed: int
) -> list[dict[str, float]]:
    """Fit `head` on the sequences' phrases (in place); per-epoch mean loss and training accuracy."""
    if not any(s.phrases for s in sequences):
        raise ModelError("no annotated pick-and-place phrases to train the role head on")

    def batch_loss(chosen: Sequence[TextSequence]) -> tuple[torch.Tensor, int, int]:
        logits = head_logits(head, chosen)
        labels, weights = phrase_labels(chosen)
        per_phrase = F.binary_cross_entropy_with_logits(logits, labels, reduction="none")
        right = int(((logits.detach() >= 0) == (labels >= 0.5)).sum())
        return (per_phrase * weights).sum() / weights.sum(), right, len(labels)

    head.train()
    history = fit_on_sequences(head.parameters(), sequences, config, batch_loss, seed=seed)
    head.eval()
    return history


@torch.no_grad()
def role_accuracy(head: RoleHead, sequences: Sequence[TextSequence]) -> dict[str, dict[str, float]]:
    """Accuracy (k, n, rate) of the head over all phrases, names, typed phrases, and the names of
    destination-first instructions."""
    if not sequences:
        return {}
    labels, _ = phrase_labels(sequences)
    right = ((head_logits(head, sequences) >= 0) == (labels >= 0.5)).tolist()
    kinds = [(e, s.dst_first) for s in sequences for _, _, e in s.phrases]
    groups = {
        "all": [True] * len(kinds),
        "names": [e == "name" for e, _ in kinds],
        "typed": [e != "name" for e, _ in kinds],
        "names_destination_first": [e == "name" and first for e, first in kinds],
    }
    out = {}
    for group, member in groups.items():
        n = sum(member)
        k = sum(r for r, m in zip(right, member, strict=True) if m)
        out[group] = {"k": k, "n": n, "rate": k / n if n else float("nan")}
    return out


def with_role_head(model: IMDETRModel) -> IMDETRModel:
    """A copy of a (trained) network with a fresh role head; every other tensor is the same."""
    from toolkit.model.imdetr import build_model

    config = dataclasses.replace(model.config, role_head=True)
    fresh = build_model(config)
    state = {k: v for k, v in model.state_dict().items() if not k.startswith("role_head.")}
    result = fresh.load_state_dict(state, strict=False)
    missing = [k for k in result.missing_keys if not k.startswith("role_head.")]
    if missing or result.unexpected_keys:
        raise ModelError(
            f"cannot add a role head: missing {missing[:5]}, unexpected {result.unexpected_keys[:5]}"
        )
    fresh.requires_grad_(False)
    assert fresh.role_head is not None
    fresh.role_head.requires_grad_(True)
    return fresh.eval()


def train_roles(
    checkpoint_dir: Path,
    data_dir: Path,
    out_dir: Path,
    *,
    config: HeadFitConfig | None = None,
    seed: int = 0,
    progress: bool = True,
    features_cache: Path | None = None,
) -> dict[str, Any]:
    """Add a role head to the checkpoint in `checkpoint_dir`, fit it on `data_dir`'s pick-and-place
    instructions (every 20th scene for validation), write the checkpoint to `out_dir` with the
    head's record in its meta (`role_head`) and return that record. `features_cache`: a folder
    that keeps the frozen network's features (`text_features.cached_sequences`)."""
    from toolkit.model.checkpoint import load_model

    cfg = config or HeadFitConfig()
    t0 = time.perf_counter()
    model = with_role_head(load_model(checkpoint_dir))
    train_seq, val_seq = (
        [s for s in part if s.phrases]
        for part in cached_sequences(
            model, data_dir, features_cache, keep=lambda i: bool(annotated_roles(i)),
            batch=cfg.instructions_per_pass, progress=progress,
        )
    )
    features_s = time.perf_counter() - t0
    assert model.role_head is not None
    history = fit_head(model.role_head, train_seq, cfg, seed=seed)
    record = {
        "data": str(data_dir),
        "seed": seed,
        "config": dataclasses.asdict(cfg),
        "phrases": {
            "train": sum(len(s.phrases) for s in train_seq),
            "val": sum(len(s.phrases) for s in val_seq),
        },
        "instructions": {"train": len(train_seq), "val": len(val_seq)},
        "train_accuracy": role_accuracy(model.role_head, train_seq),
        "val_accuracy": role_accuracy(model.role_head, val_seq),
        "final_loss": history[-1]["loss"],
        "features_s": round(features_s, 1),
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    save_with_record(checkpoint_dir, model, out_dir, "role_head", record)
    (Path(out_dir) / "role_history.json").write_text(json.dumps(history, indent=1))
    return record


__all__ = [
    "ROLES",
    "annotated_roles",
    "destination_first",
    "fit_head",
    "phrase_role",
    "role_accuracy",
    "train_roles",
    "with_role_head",
]
