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
token features (`RoleSequence`, optionally on disk, so that the head can be
fitted again without the pass), and only the head is fitted on them (AdamW,
binary cross-entropy, each phrase one example). Destination-first word
orders are rare in the generated data (3 of the 94 training templates), so
their phrases weigh more (up to `DST_FIRST_WEIGHT` times, so that both
orders weigh alike): the head is to learn the role from the words, not from
the order. The result is the same checkpoint with the head added; every
other tensor is unchanged.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch.nn import functional as F

from toolkit.errors import ModelError

if TYPE_CHECKING:
    from toolkit.dataset.reader import Dataset
    from toolkit.language.records import Instruction
    from toolkit.model.heads import RoleHead
    from toolkit.model.imdetr import IMDETRModel
    from toolkit.model.predict import IMDETR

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


@dataclass(frozen=True)
class RoleSequence:
    """One annotated instruction with what the role head reads.

    memory: (L, d) the encoder's text tokens; hidden: (L, 384) MiniLM's states
    (both float32, L tokens with [CLS] and [SEP]). phrases: (token indices,
    role 0 = src / 1 = dst, entity type) per annotated phrase.
    """

    memory: torch.Tensor
    hidden: torch.Tensor
    phrases: tuple[tuple[tuple[int, ...], int, str], ...]
    dst_first: bool
    scene_id: str
    instruction_id: str


@dataclass(frozen=True)
class RoleTrainConfig:
    """Fitting the head: epochs over the cached instructions, AdamW settings, instructions per step."""

    epochs: int = 60
    lr: float = 2e-3
    weight_decay: float = 1e-4
    batch_size: int = 64
    instructions_per_pass: int = 8

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1 or self.instructions_per_pass < 1:
            raise ModelError("epochs, batch_size and instructions_per_pass must be >= 1")
        if self.lr <= 0:
            raise ModelError(f"lr must be > 0, got {self.lr}")


def head_logits(head: RoleHead, sequences: Sequence[RoleSequence]) -> torch.Tensor:
    """(N,) dst logits of every phrase of the sequences, in order: the mean over each phrase's
    tokens of the head's token logits, as `phrase_role` takes them at inference."""
    length = max(len(s.memory) for s in sequences)
    b = len(sequences)
    memory = torch.zeros(b, length, sequences[0].memory.shape[1])
    hidden = torch.zeros(b, length, sequences[0].hidden.shape[1])
    pad = torch.ones(b, length, dtype=torch.bool)
    for i, s in enumerate(sequences):
        n = len(s.memory)
        memory[i, :n], hidden[i, :n], pad[i, :n] = s.memory, s.hidden, False
    tokens = head(memory, hidden, pad)
    return torch.stack(
        [tokens[i, list(idx)].mean() for i, s in enumerate(sequences) for idx, _, _ in s.phrases]
    )


def phrase_labels(sequences: Sequence[RoleSequence]) -> tuple[torch.Tensor, torch.Tensor]:
    """(roles, weights) of every phrase, in `head_logits` order (see the module docstring for weights)."""
    roles = [role for s in sequences for _, role, _ in s.phrases]
    first = [s.dst_first for s in sequences for _ in s.phrases]
    share = sum(first) / max(1, len(first))
    boost = min(DST_FIRST_WEIGHT, (1 - share) / share) if share else 1.0
    weights = [boost if f else 1.0 for f in first]
    return torch.tensor(roles, dtype=torch.float32), torch.tensor(weights)


def collect_sequences(
    predictor: IMDETR,
    instructions: Sequence[Instruction],
    frames: Callable[[Instruction], Any],
    *,
    batch: int = 8,
    progress: Any = None,
) -> list[RoleSequence]:
    """Run the frozen network over pick-and-place instructions and keep their token features.

    `frames(instruction)` gives the view's `ViewFrame` (its observation's RGB-D and camera); the
    proposals are the RGB-D proposals a trial makes of it.
    """
    from toolkit.model.preprocess import checked_proposals
    from toolkit.model.spans import token_indices
    from toolkit.perception.proposals import propose_boxes

    chosen = [i for i in instructions if annotated_roles(i)]
    task = None if progress is None else progress.add_task("role features", total=len(chosen))
    out: list[RoleSequence] = []
    for start in range(0, len(chosen), batch):
        group = chosen[start : start + batch]
        observations = [frames(i).observation for i in group]
        given = [
            propose_boxes(o.rgb, o.depth_m, o.intrinsics, world_from_camera=o.world_from_camera)
            for o in observations
        ]
        with torch.inference_mode():
            images, texts = predictor.encode(
                [o.rgb for o in observations], [o.depth_m for o in observations], [i.text for i in group]
            )
            queries = [
                checked_proposals(g, o.rgb.shape[1], o.rgb.shape[0], predictor.config.num_queries)[0]
                for g, o in zip(given, observations, strict=True)
            ]
            outputs = predictor.forward(images, texts, queries)
        for k, (instruction, text) in enumerate(zip(group, texts, strict=True)):
            n = len(text.char_spans)
            phrases = tuple(
                (tuple(idx), ROLES.index(role), entity_type)
                for s, e, entity_type, role in annotated_roles(instruction)
                if (idx := token_indices(text.char_spans, s, e))
            )
            if phrases:
                out.append(
                    RoleSequence(
                        memory=outputs["text_memory"][k, :n].float().clone(),
                        hidden=text.hidden.float().clone(),
                        phrases=phrases,
                        dst_first=destination_first(instruction),
                        scene_id=instruction.scene_id,
                        instruction_id=str(instruction.meta.get("instruction_id", "")),
                    )
                )
        if task is not None:
            progress.advance(task, len(group))
    return out


def save_sequences(path: Path, sequences: Sequence[RoleSequence]) -> None:
    """Cached features as safetensors (the tensors) with a JSON index beside them (`<path>.json`)."""
    from safetensors.torch import save_file

    tensors = {}
    for i, s in enumerate(sequences):
        tensors[f"{i}.memory"], tensors[f"{i}.hidden"] = s.memory.contiguous(), s.hidden.contiguous()
    index = [
        {
            "phrases": [[list(t), r, e] for t, r, e in s.phrases],
            "dst_first": s.dst_first,
            "scene_id": s.scene_id,
            "instruction_id": s.instruction_id,
        }
        for s in sequences
    ]
    path.parent.mkdir(parents=True, exist_ok=True)
    save_file(tensors, str(path))
    Path(f"{path}.json").write_text(json.dumps(index))


def load_sequences(path: Path) -> list[RoleSequence]:
    """What `save_sequences` wrote."""
    from safetensors.torch import load_file

    tensors = load_file(str(path))
    index = json.loads(Path(f"{path}.json").read_text())
    return [
        RoleSequence(
            tensors[f"{i}.memory"],
            tensors[f"{i}.hidden"],
            tuple((tuple(t), int(r), str(e)) for t, r, e in entry["phrases"]),
            bool(entry["dst_first"]),
            str(entry["scene_id"]),
            str(entry["instruction_id"]),
        )
        for i, entry in enumerate(index)
    ]


def fit_head(
    head: RoleHead, sequences: Sequence[RoleSequence], config: RoleTrainConfig, *, seed: int
) -> list[dict[str, float]]:
    """Fit `head` on the sequences' phrases (in place); per-epoch mean loss and training accuracy."""
    if not sequences:
        raise ModelError("no annotated pick-and-place phrases to train the role head on")
    torch.manual_seed(seed)
    optimizer = torch.optim.AdamW(head.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    steps = config.epochs * math.ceil(len(sequences) / config.batch_size)
    step, history = 0, []
    head.train()
    for epoch in range(config.epochs):
        order = np.random.default_rng([seed, epoch]).permutation(len(sequences))
        losses, right, total = [], 0, 0
        for start in range(0, len(order), config.batch_size):
            chosen = [sequences[int(i)] for i in order[start : start + config.batch_size]]
            logits = head_logits(head, chosen)
            labels, weights = phrase_labels(chosen)
            per_phrase = F.binary_cross_entropy_with_logits(logits, labels, reduction="none")
            loss = (per_phrase * weights).sum() / weights.sum()
            for group in optimizer.param_groups:  # cosine decay to 5%
                group["lr"] = config.lr * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * step / steps)))
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            step += 1
            losses.append(float(loss.detach()))
            right += int(((logits.detach() >= 0) == (labels >= 0.5)).sum())
            total += len(labels)
        history.append({"epoch": epoch + 1, "loss": float(np.mean(losses)), "accuracy": right / total})
    head.eval()
    return history


@torch.no_grad()
def role_accuracy(head: RoleHead, sequences: Sequence[RoleSequence]) -> dict[str, dict[str, float]]:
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


def _split(dataset: Dataset) -> tuple[list[Instruction], list[Instruction]]:
    from toolkit.model.dataset_io import is_validation_scene

    train: list[Instruction] = []
    val: list[Instruction] = []
    for instruction in dataset.iter_instructions(instruction_class="pick-and-place"):
        (val if is_validation_scene(instruction.scene_id) else train).append(instruction)
    return train, val


def train_roles(
    checkpoint_dir: Path,
    data_dir: Path,
    out_dir: Path,
    *,
    config: RoleTrainConfig | None = None,
    seed: int = 0,
    progress: bool = True,
    features_cache: Path | None = None,
) -> dict[str, Any]:
    """Add a role head to the checkpoint in `checkpoint_dir`, fit it on `data_dir`'s pick-and-place
    instructions (every 20th scene for validation), write the checkpoint to `out_dir` with the
    head's record in its meta (`role_head`) and return that record. `features_cache`: a folder
    that keeps the frozen network's features (read when they are there, else written), so that
    the head can be fitted again without the pass; the same checkpoint and data are assumed."""
    from toolkit.dataset.reader import open_dataset
    from toolkit.model.checkpoint import load_model, read_checkpoint_config, save_checkpoint
    from toolkit.model.config import TrainConfig
    from toolkit.model.predict import IMDETR
    from toolkit.progress import progress_bar

    cfg = config or RoleTrainConfig()
    t0 = time.perf_counter()
    saved = read_checkpoint_config(checkpoint_dir)
    model = with_role_head(load_model(checkpoint_dir))
    cached = [] if features_cache is None else [features_cache / f"{s}.safetensors" for s in ("train", "val")]
    if cached and all(p.exists() for p in cached):
        train_seq, val_seq = (load_sequences(p) for p in cached)
    else:
        predictor, dataset = IMDETR(model), open_dataset(data_dir)
        train, val = _split(dataset)
        frames = _frames(dataset)
        with progress_bar() if progress else contextlib.nullcontext() as bar:
            train_seq = collect_sequences(
                predictor, train, frames, batch=cfg.instructions_per_pass, progress=bar
            )
            val_seq = collect_sequences(predictor, val, frames, batch=cfg.instructions_per_pass, progress=bar)
        for path, sequences in zip(cached, (train_seq, val_seq), strict=False):
            save_sequences(path, sequences)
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
    train_config = None if saved.get("train") is None else TrainConfig.from_dict(saved["train"])
    meta = {**saved.get("meta", {}), "role_head": record}
    save_checkpoint(Path(out_dir), model, train_config=train_config, meta=meta)
    (Path(out_dir) / "role_history.json").write_text(json.dumps(history, indent=1))
    return record


def _frames(dataset: Dataset) -> Callable[[Instruction], Any]:
    def frame(instruction: Instruction) -> Any:
        return dataset.view_frame(instruction.scene_id, instruction.view)

    return frame


__all__ = [
    "ROLES",
    "RoleSequence",
    "RoleTrainConfig",
    "annotated_roles",
    "collect_sequences",
    "destination_first",
    "fit_head",
    "load_sequences",
    "phrase_role",
    "role_accuracy",
    "save_sequences",
    "train_roles",
    "with_role_head",
]
