"""The role of every phrase of a pick-and-place instruction (src or dst), and how the role head learns it.

A name says which object, not what to do with it: in "Scoop up Ian and put
it on Юлий" both phrases are names. The role head (`heads.RoleHead`) reads
each token of the cross-modal encoder's text output beside MiniLM's state of
the same token and gives a logit of "dst"; a phrase's role is the sigmoid of
the mean of its tokens' logits, "dst" from 0.5 up (`phrase_role`).

Supervision comes from the data: the generator knows each phrase's object, and
the object is the instruction's src or its dst (`annotated_roles`), for
typed phrases and names alike. Training (`train_roles`) keeps the shipped
network frozen: one pass of it over the training instructions (in eval mode,
exactly as at inference, on RGB-D proposals) caches every phrase's token
features, and only the head is fitted on them (AdamW, binary cross-entropy,
each phrase one example). The result is the same checkpoint with the head
added; every other tensor is unchanged.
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
class RolePhrase:
    """One annotated phrase with the features the role head reads.

    features: (T, d + 384) float32, per token of the phrase: the encoder's text
    output, then MiniLM's hidden state. role: 0 = src, 1 = dst.
    """

    features: torch.Tensor
    role: int
    entity_type: str
    dst_first: bool
    scene_id: str
    instruction_id: str


@dataclass(frozen=True)
class RoleTrainConfig:
    """Fitting the head: epochs over the cached phrases, AdamW settings, phrases per step."""

    epochs: int = 60
    lr: float = 2e-3
    weight_decay: float = 1e-4
    batch_size: int = 128
    instructions_per_pass: int = 8

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1 or self.instructions_per_pass < 1:
            raise ModelError("epochs, batch_size and instructions_per_pass must be >= 1")
        if self.lr <= 0:
            raise ModelError(f"lr must be > 0, got {self.lr}")


def head_logits(head: RoleHead, phrases: Sequence[RolePhrase]) -> torch.Tensor:
    """(N,) phrase logits of dst: the mean over each phrase's tokens, as `phrase_role` takes it."""
    tokens = torch.cat([p.features for p in phrases])
    owner = torch.repeat_interleave(
        torch.arange(len(phrases)), torch.tensor([len(p.features) for p in phrases])
    )
    per_token = head.mlp(tokens).squeeze(-1)
    sums = torch.zeros(len(phrases)).index_add(0, owner, per_token)
    return sums / torch.bincount(owner, minlength=len(phrases)).clamp(min=1)


def collect_phrases(
    predictor: IMDETR,
    instructions: Sequence[Instruction],
    frames: Callable[[Instruction], Any],
    *,
    batch: int = 8,
    progress: Any = None,
) -> list[RolePhrase]:
    """Run the frozen network over pick-and-place instructions and keep their phrases' token features.

    `frames(instruction)` gives the view's `ViewFrame` (its observation's RGB-D and camera); the
    proposals are the RGB-D proposals a trial makes of it.
    """
    from toolkit.model.preprocess import checked_proposals
    from toolkit.model.spans import token_indices
    from toolkit.perception.proposals import propose_boxes

    chosen = [i for i in instructions if annotated_roles(i)]
    task = None if progress is None else progress.add_task("role features", total=len(chosen))
    out: list[RolePhrase] = []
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
            joined = torch.cat([outputs["text_memory"][k, :n].float(), text.hidden.float()], dim=-1)
            dst_first = destination_first(instruction)
            for s, e, entity_type, role in annotated_roles(instruction):
                idx = token_indices(text.char_spans, s, e)
                if idx:
                    out.append(
                        RolePhrase(
                            features=joined[idx].clone(),
                            role=ROLES.index(role),
                            entity_type=entity_type,
                            dst_first=dst_first,
                            scene_id=instruction.scene_id,
                            instruction_id=str(instruction.meta.get("instruction_id", "")),
                        )
                    )
        if task is not None:
            progress.advance(task, len(group))
    return out


def fit_head(
    head: RoleHead, phrases: Sequence[RolePhrase], config: RoleTrainConfig, *, seed: int
) -> list[dict[str, float]]:
    """Fit `head` on the phrases (in place); per-epoch mean loss and training accuracy."""
    if not phrases:
        raise ModelError("no annotated pick-and-place phrases to train the role head on")
    torch.manual_seed(seed)
    optimizer = torch.optim.AdamW(head.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    labels = torch.tensor([float(p.role) for p in phrases])
    steps = config.epochs * math.ceil(len(phrases) / config.batch_size)
    step, history = 0, []
    head.train()
    for epoch in range(config.epochs):
        order = np.random.default_rng([seed, epoch]).permutation(len(phrases))
        losses, right = [], 0
        for start in range(0, len(order), config.batch_size):
            idx = order[start : start + config.batch_size]
            logits = head_logits(head, [phrases[int(i)] for i in idx])
            loss = F.binary_cross_entropy_with_logits(logits, labels[idx])
            for group in optimizer.param_groups:  # cosine decay to 5%
                group["lr"] = config.lr * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * step / steps)))
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            step += 1
            losses.append(float(loss.detach()))
            right += int(((logits.detach() >= 0) == (labels[idx] >= 0.5)).sum())
        history.append({"epoch": epoch + 1, "loss": float(np.mean(losses)), "accuracy": right / len(phrases)})
    head.eval()
    return history


@torch.no_grad()
def role_accuracy(head: RoleHead, phrases: Sequence[RolePhrase]) -> dict[str, dict[str, float]]:
    """Accuracy (k, n, rate) of the head over all phrases, names, typed phrases, and destination-first
    instructions' names."""
    if not phrases:
        return {}
    right = ((head_logits(head, phrases) >= 0) == torch.tensor([p.role == 1 for p in phrases])).tolist()
    groups = {
        "all": [True] * len(phrases),
        "names": [p.entity_type == "name" for p in phrases],
        "typed": [p.entity_type != "name" for p in phrases],
        "names_destination_first": [p.entity_type == "name" and p.dst_first for p in phrases],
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
) -> dict[str, Any]:
    """Add a role head to the checkpoint in `checkpoint_dir`, fit it on `data_dir`'s pick-and-place
    instructions (every 20th scene for validation), write the checkpoint to `out_dir` with the
    head's record in its meta (`role_head`) and return that record."""
    from toolkit.dataset.reader import open_dataset
    from toolkit.model.checkpoint import load_model, read_checkpoint_config, save_checkpoint
    from toolkit.model.config import TrainConfig
    from toolkit.model.predict import IMDETR
    from toolkit.progress import progress_bar

    cfg = config or RoleTrainConfig()
    t0 = time.perf_counter()
    saved = read_checkpoint_config(checkpoint_dir)
    model = with_role_head(load_model(checkpoint_dir))
    predictor = IMDETR(model)
    dataset = open_dataset(data_dir)
    train, val = _split(dataset)
    frames = _frames(dataset)
    with progress_bar() if progress else contextlib.nullcontext() as bar:
        train_phrases = collect_phrases(
            predictor, train, frames, batch=cfg.instructions_per_pass, progress=bar
        )
        val_phrases = collect_phrases(predictor, val, frames, batch=cfg.instructions_per_pass, progress=bar)
    features_s = time.perf_counter() - t0
    assert model.role_head is not None
    history = fit_head(model.role_head, train_phrases, cfg, seed=seed)
    record = {
        "data": str(data_dir),
        "seed": seed,
        "config": dataclasses.asdict(cfg),
        "phrases": {"train": len(train_phrases), "val": len(val_phrases)},
        "instructions": {"train": len(train), "val": len(val)},
        "train_accuracy": role_accuracy(model.role_head, train_phrases),
        "val_accuracy": role_accuracy(model.role_head, val_phrases),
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
    "RolePhrase",
    "RoleTrainConfig",
    "annotated_roles",
    "collect_phrases",
    "destination_first",
    "fit_head",
    "phrase_role",
    "role_accuracy",
    "train_roles",
    "with_role_head",
]
