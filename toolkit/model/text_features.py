"""The frozen network's text features of a dataset's instructions, and fitting a head on them.

Two heads are fitted after the network, with every other tensor frozen: the
role head (`toolkit.model.roles`) and the text heads, class and phrase tags
(`toolkit.model.text_heads`). Both read only the cross-modal encoder's text
tokens and MiniLM's states, so one pass of the encoder over the data (eval
mode, RGB-D proposals, exactly as at inference; the decoder is not needed)
gives all they learn from: a
`TextSequence` per instruction, kept on disk when asked (`features_cache`),
so that a head can be fitted again without the pass. `fit_on_sequences` is
the loop both share (AdamW, cosine decay to 5%, a fresh order per epoch);
each head brings its own loss.
"""

from __future__ import annotations

import contextlib
import json
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from toolkit.errors import ModelError

if TYPE_CHECKING:
    from toolkit.dataset.reader import Dataset
    from toolkit.language.records import Instruction
    from toolkit.model.imdetr import IMDETRModel
    from toolkit.model.predict import IMDETR

# Loss of a batch -> (loss, right, total) for the training accuracy.
BatchLoss = Callable[[Sequence["TextSequence"]], tuple[torch.Tensor, int, int]]


@dataclass(frozen=True)
class TextSequence:
    """One instruction with what a text-side head reads, and its labels.

    memory: (L, d) the encoder's text tokens; hidden: (L, 384) MiniLM's states
    (both float32, L tokens with [CLS] and [SEP]). phrases: (token indices,
    role 0 = src / 1 = dst, entity type) per phrase of a pick-and-place
    instruction whose object is its src or dst (`roles.annotated_roles`);
    dst_first: its destination is named first. class_idx: the instruction's
    class in `INSTRUCTION_CLASSES`; bio: its tag per token (`spans.bio_targets`).
    """

    memory: torch.Tensor
    hidden: torch.Tensor
    phrases: tuple[tuple[tuple[int, ...], int, str], ...]
    dst_first: bool
    scene_id: str
    instruction_id: str
    class_idx: int
    bio: tuple[int, ...]


@dataclass(frozen=True)
class HeadFitConfig:
    """Fitting a head: epochs over the cached instructions, AdamW settings, instructions per step,
    and instructions per pass of the network when collecting."""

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


def collect_sequences(
    predictor: IMDETR,
    instructions: Sequence[Instruction],
    frames: Callable[[Instruction], Any],
    *,
    batch: int = 8,
    progress: Any = None,
) -> list[TextSequence]:
    """Run the frozen encoder over the instructions and keep their text features and labels.

    `frames(instruction)` gives the view's `ViewFrame` (its observation's RGB-D and camera); the
    proposals are the RGB-D proposals a trial makes of it.
    """
    from toolkit.language.records import INSTRUCTION_CLASSES
    from toolkit.model.preprocess import checked_proposals
    from toolkit.model.roles import ROLES, annotated_roles, destination_first
    from toolkit.model.spans import bio_targets, token_indices
    from toolkit.perception.proposals import propose_boxes

    task = None if progress is None else progress.add_task("text features", total=len(instructions))
    out: list[TextSequence] = []
    for start in range(0, len(instructions), batch):
        group = instructions[start : start + batch]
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
            _, encoded = predictor.encoded(images, texts, queries)
        for k, (instruction, text) in enumerate(zip(group, texts, strict=True)):
            n = len(text.char_spans)
            phrases = tuple(
                (tuple(idx), ROLES.index(role), entity_type)
                for s, e, entity_type, role in annotated_roles(instruction)
                if (idx := token_indices(text.char_spans, s, e))
            )
            spans = [(s.start, s.end, s.entity_type) for s in instruction.spans]
            out.append(
                TextSequence(
                    memory=encoded.text_memory[k, :n].float().clone(),
                    hidden=text.hidden.float().clone(),
                    phrases=phrases,
                    dst_first=destination_first(instruction),
                    scene_id=instruction.scene_id,
                    instruction_id=str(instruction.meta.get("instruction_id", "")),
                    class_idx=INSTRUCTION_CLASSES.index(instruction.instruction_class),
                    bio=tuple(bio_targets(text.char_spans, spans)),
                )
            )
        if task is not None:
            progress.advance(task, len(group))
    return out


def save_sequences(path: Path, sequences: Sequence[TextSequence]) -> None:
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
            "class_idx": s.class_idx,
            "bio": list(s.bio),
        }
        for s in sequences
    ]
    path.parent.mkdir(parents=True, exist_ok=True)
    save_file(tensors, str(path))
    Path(f"{path}.json").write_text(json.dumps(index))


def load_sequences(path: Path) -> list[TextSequence]:
    """What `save_sequences` wrote. Caches written before the text heads were fitted hold
    pick-and-place instructions only and no labels for them: class -1, no tags."""
    from safetensors.torch import load_file

    tensors = load_file(str(path))
    index = json.loads(Path(f"{path}.json").read_text())
    return [
        TextSequence(
            tensors[f"{i}.memory"],
            tensors[f"{i}.hidden"],
            tuple((tuple(t), int(r), str(e)) for t, r, e in entry["phrases"]),
            bool(entry["dst_first"]),
            str(entry["scene_id"]),
            str(entry["instruction_id"]),
            int(entry.get("class_idx", -1)),
            tuple(int(t) for t in entry.get("bio", ())),
        )
        for i, entry in enumerate(index)
    ]


def cached_sequences(
    model: IMDETRModel,
    data_dir: Path,
    features_cache: Path | None,
    *,
    keep: Callable[[Instruction], bool],
    batch: int,
    progress: bool,
) -> tuple[list[TextSequence], list[TextSequence]]:
    """(train, validation) sequences of the dataset's instructions that `keep` takes (every 20th
    scene for validation): read from `features_cache` when it holds them, else collected with
    `model` (and written there). The cache is assumed to be of the same checkpoint and data."""
    from toolkit.dataset.reader import open_dataset
    from toolkit.model.predict import IMDETR
    from toolkit.progress import progress_bar

    cached = [] if features_cache is None else [features_cache / f"{s}.safetensors" for s in ("train", "val")]
    if cached and all(p.exists() for p in cached):
        train, val = (load_sequences(p) for p in cached)
        return train, val
    predictor, dataset = IMDETR(model), open_dataset(data_dir)
    parts = split_instructions(i for i in dataset.iter_instructions() if keep(i))
    frames = _frames(dataset)
    with progress_bar() if progress else contextlib.nullcontext() as bar:
        train, val = (collect_sequences(predictor, part, frames, batch=batch, progress=bar) for part in parts)
    for path, sequences in zip(cached, (train, val), strict=False):
        save_sequences(path, sequences)
    return train, val


def split_instructions(instructions: Iterable[Instruction]) -> tuple[list[Instruction], list[Instruction]]:
    """(train, validation): every 20th scene is for validation, as in the network's training."""
    from toolkit.model.dataset_io import is_validation_scene

    train: list[Instruction] = []
    val: list[Instruction] = []
    for instruction in instructions:
        (val if is_validation_scene(instruction.scene_id) else train).append(instruction)
    return train, val


def fit_on_sequences(
    parameters: Iterable[torch.nn.Parameter],
    sequences: Sequence[TextSequence],
    config: HeadFitConfig,
    batch_loss: BatchLoss,
    *,
    seed: int,
) -> list[dict[str, float]]:
    """Fit `parameters` on `batch_loss` over the sequences (in place); per-epoch mean loss and
    training accuracy."""
    if not sequences:
        raise ModelError("no instructions to fit the head on")
    torch.manual_seed(seed)
    optimizer = torch.optim.AdamW(list(parameters), lr=config.lr, weight_decay=config.weight_decay)
    steps = config.epochs * math.ceil(len(sequences) / config.batch_size)
    step, history = 0, []
    for epoch in range(config.epochs):
        order = np.random.default_rng([seed, epoch]).permutation(len(sequences))
        losses, right, total = [], 0, 0
        for start in range(0, len(order), config.batch_size):
            chosen = [sequences[int(i)] for i in order[start : start + config.batch_size]]
            loss, k, n = batch_loss(chosen)
            for group in optimizer.param_groups:  # cosine decay to 5%
                group["lr"] = config.lr * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * step / steps)))
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            step += 1
            losses.append(float(loss.detach()))
            right, total = right + k, total + n
        history.append(
            {"epoch": epoch + 1, "loss": float(np.mean(losses)), "accuracy": right / max(1, total)}
        )
    return history


def padded(sequences: Sequence[TextSequence]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(memory (B, L, d), hidden (B, L, 384), pad (B, L) True = padding) of a batch."""
    length = max(len(s.memory) for s in sequences)
    b = len(sequences)
    memory = torch.zeros(b, length, sequences[0].memory.shape[1])
    hidden = torch.zeros(b, length, sequences[0].hidden.shape[1])
    pad = torch.ones(b, length, dtype=torch.bool)
    for i, s in enumerate(sequences):
        n = len(s.memory)
        memory[i, :n], hidden[i, :n], pad[i, :n] = s.memory, s.hidden, False
    return memory, hidden, pad


def save_with_record(checkpoint_dir: Path, model: IMDETRModel, out_dir: Path, key: str,
                     record: dict[str, Any]) -> None:
    """Write `model` to `out_dir` with `checkpoint_dir`'s training config and meta, plus `record`
    under `meta[key]`."""
    from toolkit.model.checkpoint import read_checkpoint_config, save_checkpoint
    from toolkit.model.config import TrainConfig

    saved = read_checkpoint_config(checkpoint_dir)
    train_config = None if saved.get("train") is None else TrainConfig.from_dict(saved["train"])
    meta = {**saved.get("meta", {}), key: record}
    save_checkpoint(Path(out_dir), model, train_config=train_config, meta=meta)


def _frames(dataset: Dataset) -> Callable[[Instruction], Any]:
    def frame(instruction: Instruction) -> Any:
        return dataset.view_frame(instruction.scene_id, instruction.view)

    return frame
