"""Training loop of I-MDETR: cached frozen features, AdamW, bf16 autocast, per-epoch validation.

Samples stream in: `train_imdetr` takes any iterable of `GroundingSample`
(a list, or a reader that loads images from disk as it goes) and reads it
once (`sample_index.index_samples`). With the frozen backbone (the default)
only labels, proposals and the cached features stay in memory (~160 KB per
distinct 320x240 image as float16, plus the MiniLM states per distinct
text); with an unfrozen backbone the RGB-D arrays are kept too, so the
dataset must fit in memory.

Output folder:
    checkpoint/   the latest epoch (model.safetensors, config.json,
                  optimizer.safetensors, train_state.json) - resume reads it
    best/         the epoch with the best ICR + PR + BR on validation
    metrics.json  per-epoch history and the final validation metrics
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from toolkit.errors import ModelError
from toolkit.model.augment import augment_batch, filler_words
from toolkit.model.checkpoint import load_training_state, save_checkpoint, save_training_state
from toolkit.model.config import TrainConfig
from toolkit.model.features import (
    FeatureCache,
    ImageFeatures,
    TextFeatures,
    cached_text_features,
    collate,
    compute_image_features,
    compute_text_features,
    learned_query_inputs,
)
from toolkit.model.imdetr import IMDETRModel, ModelInputs, build_model
from toolkit.model.losses import compute_losses, match_queries
from toolkit.model.metrics import score_instruction, summarise
from toolkit.model.precision import autocast, resolve_precision
from toolkit.model.records import GroundingSample, SampleLabels
from toolkit.model.runtime import torch_threads
from toolkit.model.sample_index import IndexedSample, index_samples
from toolkit.model.targets import SampleTargets, build_targets

log = logging.getLogger(__name__)


def _batch_features(
    model: IMDETRModel,
    batch: Sequence[IndexedSample],
    cache: FeatureCache,
    precision: str,
    texts: Sequence[str] | None = None,
) -> tuple[list[ImageFeatures], list[TextFeatures]]:
    """Image and text features of a batch; ``texts`` replaces the samples' own (augmented, not cached)."""
    cfg = model.config
    if cfg.freeze_backbone:
        images = [_cached_image(cache, p.key) for p in batch]
    else:
        pixels = [_pixels(p) for p in batch]
        images = compute_image_features(
            model, [rgb for rgb, _ in pixels], [depth for _, depth in pixels], precision=precision
        )
    if texts is None:
        texts = [p.labels.text for p in batch]
        if cfg.freeze_text:
            return images, cached_text_features(model, texts, cache, precision=precision)
    if cfg.freeze_text:
        with torch.no_grad():
            return images, compute_text_features(model, texts, precision=precision)
    return images, compute_text_features(model, texts, precision=precision)


def _cached_image(cache: FeatureCache, key: str) -> ImageFeatures:
    feats = cache.get_image(key)
    if feats is None:
        raise ModelError(f"image {key} is not in the feature cache (was the sample indexed?)")
    return feats


def _pixels(item: IndexedSample) -> tuple[np.ndarray, np.ndarray]:
    if item.pixels is None:
        raise ModelError("an unfrozen backbone needs samples indexed with their pixels")
    return item.pixels


def _inputs(
    model: IMDETRModel,
    batch: Sequence[IndexedSample],
    cache: FeatureCache,
    precision: str,
    texts: Sequence[str] | None = None,
) -> tuple[ModelInputs, list[TextFeatures]]:
    images, text_feats = _batch_features(model, batch, cache, precision, texts)
    inputs = collate(images, text_feats, [p.proposals for p in batch], model.config.num_queries)
    if model.config.query_mode == "learned":
        inputs = learned_query_inputs(inputs, model.config.num_queries)
    return inputs, text_feats


def _make_optimizer(model: IMDETRModel, train: TrainConfig) -> torch.optim.Optimizer:
    pretrained = ("backbone.", "text_encoder.model.")
    head: list[torch.nn.Parameter] = []
    base: list[torch.nn.Parameter] = []
    for name, param in model.named_parameters():
        if param.requires_grad:
            (base if name.startswith(pretrained) else head).append(param)
    groups = [{"params": head, "lr": train.lr, "base_lr": train.lr}]
    if base:
        groups.append({"params": base, "lr": train.lr_backbone, "base_lr": train.lr_backbone})
    return torch.optim.AdamW(groups, lr=train.lr, weight_decay=train.weight_decay)


def _set_lr(optimizer: torch.optim.Optimizer, step: int, total: int, warmup: int) -> None:
    warm = min(1.0, (step + 1) / max(1, warmup))
    cosine = 0.5 * (1 + math.cos(math.pi * min(step, total) / max(1, total)))
    for group in optimizer.param_groups:
        group["lr"] = group["base_lr"] * warm * (0.05 + 0.95 * cosine)


def train_step(
    model: IMDETRModel,
    optimizer: torch.optim.Optimizer,
    inputs: ModelInputs,
    targets: list[SampleTargets],
    *,
    precision: str,
    grad_clip: float,
) -> dict[str, float]:
    """One optimisation step; returns the loss terms as floats (keys as `compute_losses`)."""
    with autocast(precision):
        outputs = model(inputs)
    matches = match_queries(outputs, targets, model.config, inputs.proposals)
    losses = compute_losses(outputs, targets, matches, model.config)
    optimizer.zero_grad(set_to_none=True)
    losses["loss"].backward()
    if grad_clip > 0:
        torch.nn.utils.clip_grad_norm_([p for g in optimizer.param_groups for p in g["params"]], grad_clip)
    optimizer.step()
    return {k: float(v.detach()) for k, v in losses.items()}


@torch.no_grad()
def evaluate(
    model: IMDETRModel,
    items: Sequence[IndexedSample],
    cache: FeatureCache,
    *,
    precision: str,
    batch_size: int,
) -> dict[str, float]:
    """ICR / PR / BR (see `metrics`) of ``items``."""
    model.eval()
    results = []
    for start in range(0, len(items), batch_size):
        batch = items[start : start + batch_size]
        inputs, texts = _inputs(model, batch, cache, precision)
        with autocast(precision):
            outputs = model(inputs)
        for k, p in enumerate(batch):
            results.append(
                score_instruction(
                    outputs,
                    k,
                    p.labels,
                    texts[k].char_spans,
                    model.config.temperature,
                    truncated=texts[k].truncated,
                )
            )
    return summarise(results)


def _progress(enabled: bool) -> Any:
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )

    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        TextColumn("{task.fields[info]}"),
        disable=not enabled,
    )


def train_imdetr(
    samples_train: Iterable[GroundingSample],
    samples_val: Iterable[GroundingSample],
    config: TrainConfig,
    out_dir: Path,
    *,
    seed: int,
    progress: bool = True,
    resume: bool = False,
    stop_after_epochs: int | None = None,
) -> dict[str, Any]:
    """Train I-MDETR and validate each epoch; see the module docstring for the output folder.

    ``samples_train`` / ``samples_val``: any iterables, each read once (see
    the module docstring for what stays in memory).
    Returns {"val": {ICR, PR, BR, n, n_boxed} of the last epoch, "best_val": ...,
    "history": [per-epoch dicts with losses, val metrics, samples_per_s],
    "precision": "bf16" | "fp32", "epochs_run": int}.
    ``resume`` continues from ``out_dir/checkpoint`` when it exists (the
    config saved there must equal ``config``). ``stop_after_epochs`` ends the
    run after that many epochs of the ``config.epochs`` schedule (the learning
    rate follows the full schedule), e.g. to fit a time box; resume later.
    """
    out_dir = Path(out_dir)
    with torch_threads(config.num_threads):
        precision = resolve_precision(config.precision)
        torch.manual_seed(seed)
        model = build_model(config.model)
        optimizer = _make_optimizer(model, config)
        ckpt_dir = out_dir / "checkpoint"
        state: dict[str, Any] = {"epoch": 0, "step": 0, "history": [], "best_score": -1.0}
        if resume and (ckpt_dir / "train_state.json").exists():
            state = _resume(model, optimizer, ckpt_dir, config)
        cache = FeatureCache(Path(config.cache_dir) if config.cache_dir else None)
        with _progress(progress) as bar:
            train_items = index_samples(
                samples_train, model, cache, progress=bar, description="training samples"
            )
            if not train_items:
                raise ModelError("no training samples")
            val_items = index_samples(
                samples_val, model, cache, progress=bar, description="validation samples"
            )
            out_dir.mkdir(parents=True, exist_ok=True)
            if config.model.freeze_text:
                texts = [p.labels.text for p in (*train_items, *val_items)]
                cached_text_features(model, texts, cache, precision=precision)
            _run_epochs(
                model,
                optimizer,
                train_items,
                val_items,
                cache,
                config,
                out_dir,
                seed=seed,
                state=state,
                precision=precision,
                bar=bar,
                stop_after_epochs=stop_after_epochs,
            )
    history = state["history"]
    metrics = {
        "val": history[-1]["val"] if history else {},
        "best_val": max((h["val"] for h in history), key=_score, default={}),
        "history": history,
        "precision": precision,
        "epochs_run": len(history),
    }
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2))
    return metrics


def _run_epochs(
    model: IMDETRModel,
    optimizer: torch.optim.Optimizer,
    train_items: Sequence[IndexedSample],
    val_items: Sequence[IndexedSample],
    cache: FeatureCache,
    config: TrainConfig,
    out_dir: Path,
    *,
    seed: int,
    state: dict[str, Any],
    precision: str,
    bar: Any,
    stop_after_epochs: int | None = None,
) -> None:
    targets = _targets(model, train_items)
    total_steps = math.ceil(len(train_items) / config.batch_size) * config.epochs
    last = config.epochs if stop_after_epochs is None else min(config.epochs, stop_after_epochs)
    for epoch in range(state["epoch"], last):
        record = _run_epoch(
            model,
            optimizer,
            train_items,
            targets,
            cache,
            config,
            epoch=epoch,
            seed=seed,
            state=state,
            total_steps=total_steps,
            precision=precision,
            bar=bar,
        )
        record["val"] = (
            evaluate(model, val_items, cache, precision=precision, batch_size=config.batch_size)
            if val_items
            else {}
        )
        log.info("epoch %d: %s", epoch + 1, record)
        state["history"].append(record)
        state["epoch"] = epoch + 1
        _save_epoch(out_dir, model, optimizer, config, state, record)


def _score(val: dict[str, float]) -> float:
    return float(val.get("ICR", 0.0) + val.get("PR", 0.0) + val.get("BR", 0.0))


def _targets(model: IMDETRModel, items: Sequence[IndexedSample]) -> list[SampleTargets]:
    spans = {}
    for p in items:
        if p.labels.text not in spans:
            spans[p.labels.text] = model.text_encoder.tokenize([p.labels.text]).char_spans[0]
    return [build_targets(p.labels, spans[p.labels.text]) for p in items]


def _run_epoch(
    model: IMDETRModel,
    optimizer: torch.optim.Optimizer,
    items: Sequence[IndexedSample],
    targets: Sequence[SampleTargets],
    cache: FeatureCache,
    config: TrainConfig,
    *,
    epoch: int,
    seed: int,
    state: dict[str, Any],
    total_steps: int,
    precision: str,
    bar: Any,
) -> dict[str, Any]:
    model.train()
    order = np.random.default_rng([seed, epoch]).permutation(len(items))
    words = filler_words(p.labels for p in items) if config.text_augment > 0 else ()
    task = bar.add_task(f"epoch {epoch + 1}/{config.epochs}", total=len(items), info="")
    sums: dict[str, float] = {}
    n_batches = 0
    started = time.perf_counter()
    augment_rng = np.random.default_rng([seed, epoch, 1])
    for start in range(0, len(order), config.batch_size):
        idx = order[start : start + config.batch_size]
        batch = [items[i] for i in idx]
        augmented = augment_batch([p.labels for p in batch], augment_rng, words, config.text_augment)
        inputs, batch_targets = _batch(model, batch, [targets[i] for i in idx], augmented, cache, precision)
        _set_lr(optimizer, state["step"], total_steps, config.warmup_steps)
        losses = train_step(
            model,
            optimizer,
            inputs,
            batch_targets,
            precision=precision,
            grad_clip=config.grad_clip,
        )
        state["step"] += 1
        n_batches += 1
        for k, v in losses.items():
            sums[k] = sums.get(k, 0.0) + v
        bar.update(task, advance=len(batch), info=f"loss {losses['loss']:.3f}")
    elapsed = time.perf_counter() - started
    return {
        "epoch": epoch + 1,
        "losses": {k: v / max(1, n_batches) for k, v in sums.items()},
        "samples_per_s": len(items) / max(elapsed, 1e-9),
    }


def _batch(
    model: IMDETRModel,
    batch: Sequence[IndexedSample],
    targets: list[SampleTargets],
    augmented: Sequence[SampleLabels | None],
    cache: FeatureCache,
    precision: str,
) -> tuple[ModelInputs, list[SampleTargets]]:
    """Inputs and targets of a batch; samples with augmented labels get their new text's features and targets.

    With any sample augmented, the batch's texts are encoded afresh (MiniLM is
    cheap beside the step) rather than caching one-off texts.
    """
    if all(a is None for a in augmented):
        inputs, _ = _inputs(model, batch, cache, precision)
        return inputs, targets
    texts = [p.labels.text if a is None else a.text for p, a in zip(batch, augmented, strict=True)]
    inputs, feats = _inputs(model, batch, cache, precision, texts)
    fresh = [
        t if a is None else build_targets(a, f.char_spans)
        for t, a, f in zip(targets, augmented, feats, strict=True)
    ]
    return inputs, fresh


def _save_epoch(
    out_dir: Path,
    model: IMDETRModel,
    optimizer: torch.optim.Optimizer,
    config: TrainConfig,
    state: dict[str, Any],
    record: dict[str, Any],
) -> None:
    ckpt_dir = out_dir / "checkpoint"
    meta = {"epoch": state["epoch"], "val": record.get("val", {})}
    save_checkpoint(ckpt_dir, model, train_config=config, meta=meta)
    score = _score(record.get("val", {}))
    if score > state["best_score"]:
        state["best_score"] = score
        save_checkpoint(out_dir / "best", model, train_config=config, meta=meta)
    save_training_state(ckpt_dir, optimizer, state, torch.get_rng_state())


def _resume(
    model: IMDETRModel, optimizer: torch.optim.Optimizer, ckpt_dir: Path, config: TrainConfig
) -> dict[str, Any]:
    from toolkit.model.checkpoint import load_model, read_checkpoint_config

    saved = read_checkpoint_config(ckpt_dir)
    if saved.get("train") is not None:
        saved_cfg = TrainConfig.from_dict(saved["train"])
        if saved_cfg.model != config.model:
            raise ModelError(f"cannot resume: {ckpt_dir} was trained with another model config")
    model.load_state_dict(load_model(ckpt_dir).state_dict())
    state, rng = load_training_state(ckpt_dir, optimizer)
    torch.set_rng_state(rng)
    log.info("resumed from %s at epoch %d", ckpt_dir, state["epoch"])
    return state


__all__ = ["evaluate", "train_imdetr", "train_step"]
