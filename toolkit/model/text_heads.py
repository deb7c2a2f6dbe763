"""Fitting I-MDETR's text heads again (instruction class and phrase tags) on the frozen network.

The text heads (`heads.TextHeads`) read only the cross-modal encoder's text
tokens (and MiniLM's sentence embedding for the class): the grounding, the
boxes and every other tensor do not depend on them. So new phrasings can be
taught to them without training the network again: one pass of the frozen
network over a dataset phrased with them (`text_features.cached_sequences`),
then the heads, starting from the checkpoint's own weights, are fitted on
the cached tokens with the losses of the network's training (token BIO and
class cross-entropy, at the training's weights). The data should hold the
usual mix of classes and phrasings beside the new ones
(`pipelines/text_heads.toml`), so that the heads keep what they knew.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch
from torch.nn import functional as F

from toolkit.errors import ModelError
from toolkit.model.spans import IGNORE_INDEX
from toolkit.model.text_features import (
    HeadFitConfig,
    TextSequence,
    cached_sequences,
    fit_on_sequences,
    padded,
    save_with_record,
)

if TYPE_CHECKING:
    from toolkit.model.imdetr import IMDETRModel

# Starting from trained heads: a tenth of the role head's rate and a few epochs keep them close.
TEXT_HEADS_FIT = HeadFitConfig(epochs=6, lr=2e-4)


def text_head_logits(
    model: IMDETRModel, sequences: Sequence[TextSequence]
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(bio logits (B, L, 9), class logits (B, 3), bio labels (B, L), IGNORE_INDEX on padding)."""
    from toolkit.model.imdetr import sentence_embedding

    memory, hidden, pad = padded(sequences)
    sentence = sentence_embedding(hidden, pad) if model.config.class_from_sentence else None
    bio_logits, class_logits = model.text_heads(memory, sentence)
    labels = torch.full(pad.shape, IGNORE_INDEX, dtype=torch.int64)
    for i, s in enumerate(sequences):
        labels[i, : len(s.bio)] = torch.tensor(s.bio, dtype=torch.int64)
    return bio_logits, class_logits, labels


def fit_text_heads(
    model: IMDETRModel,
    sequences: Sequence[TextSequence],
    config: HeadFitConfig,
    *,
    seed: int,
) -> list[dict[str, float]]:
    """Fit `model.text_heads` (in place; nothing else moves) on labelled sequences, with the
    network's training weights of the two losses; per-epoch mean loss and training class accuracy.
    The model comes back frozen, in eval mode."""
    unlabelled = sum(s.class_idx < 0 or len(s.bio) != len(s.memory) for s in sequences)
    if unlabelled:
        raise ModelError(f"{unlabelled} cached instructions carry no class or tags (a role-head cache?)")
    weights = model.config.losses

    def batch_loss(chosen: Sequence[TextSequence]) -> tuple[torch.Tensor, int, int]:
        bio_logits, class_logits, labels = text_head_logits(model, chosen)
        classes = torch.tensor([s.class_idx for s in chosen])
        loss = weights.bio * F.cross_entropy(
            bio_logits.flatten(0, 1), labels.flatten(), ignore_index=IGNORE_INDEX
        ) + weights.cls * F.cross_entropy(class_logits, classes)
        return loss, int((class_logits.argmax(-1) == classes).sum()), len(chosen)

    model.requires_grad_(False)
    model.text_heads.requires_grad_(True)
    model.text_heads.train()
    history = fit_on_sequences(model.text_heads.parameters(), sequences, config, batch_loss, seed=seed)
    model.text_heads.requires_grad_(False)
    model.eval()
    return history


@torch.no_grad()
def text_heads_accuracy(model: IMDETRModel, sequences: Sequence[TextSequence]) -> dict[str, dict[str, float]]:
    """Class accuracy and the share of instructions whose every token is tagged right (k, n, rate),
    over all instructions and per class."""
    from toolkit.language.records import INSTRUCTION_CLASSES

    if not sequences:
        return {}
    bio_logits, class_logits, labels = text_head_logits(model, sequences)
    class_ok = (class_logits.argmax(-1) == torch.tensor([s.class_idx for s in sequences])).tolist()
    tags_ok = ((bio_logits.argmax(-1) == labels) | (labels == IGNORE_INDEX)).all(-1).tolist()
    out = {}
    for group in ("all", *INSTRUCTION_CLASSES):
        member = [group == "all" or INSTRUCTION_CLASSES[s.class_idx] == group for s in sequences]
        n = sum(member)
        for name, ok in (("class", class_ok), ("tags", tags_ok)):
            k = sum(o for o, m in zip(ok, member, strict=True) if m)
            out[f"{name}_{group}"] = {"k": k, "n": n, "rate": k / n if n else float("nan")}
    return out


def train_text_heads(
    checkpoint_dir: Path,
    data_dir: Path,
    out_dir: Path,
    *,
    config: HeadFitConfig = TEXT_HEADS_FIT,
    seed: int = 0,
    progress: bool = True,
    features_cache: Path | None = None,
) -> dict[str, Any]:
    """Fit the text heads of the checkpoint in `checkpoint_dir` again on `data_dir`'s instructions
    (every 20th scene for validation), write the checkpoint to `out_dir` with the fit's record in
    its meta (`text_heads`, beside the validation accuracy before the fit) and return the record.
    `features_cache`: a folder that keeps the frozen network's features
    (`text_features.cached_sequences`)."""
    from toolkit.model.checkpoint import load_model

    t0 = time.perf_counter()
    model = load_model(checkpoint_dir).eval()
    train_seq, val_seq = cached_sequences(
        model, data_dir, features_cache, keep=lambda i: True, batch=config.instructions_per_pass,
        progress=progress,
    )
    features_s = time.perf_counter() - t0
    before = text_heads_accuracy(model, val_seq)
    history = fit_text_heads(model, train_seq, config, seed=seed)
    record = {
        "data": str(data_dir),
        "seed": seed,
        "config": dataclasses.asdict(config),
        "instructions": {"train": len(train_seq), "val": len(val_seq)},
        "val_accuracy_before": before,
        "val_accuracy": text_heads_accuracy(model, val_seq),
        "train_accuracy": text_heads_accuracy(model, train_seq),
        "final_loss": history[-1]["loss"],
        "features_s": round(features_s, 1),
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    save_with_record(checkpoint_dir, model, out_dir, "text_heads", record)
    (Path(out_dir) / "text_heads_history.json").write_text(json.dumps(history, indent=1))
    return record


__all__ = ["TEXT_HEADS_FIT", "fit_text_heads", "text_head_logits", "text_heads_accuracy", "train_text_heads"]
