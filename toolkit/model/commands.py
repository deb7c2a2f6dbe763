"""CLI commands ``nametk train imdetr``, ``roles`` and ``text-heads`` (registered by the CLI module)."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Annotated

import typer

from toolkit.errors import NametkError

log = logging.getLogger(__name__)

# Options of the commands that fit a head on the frozen network (roles, text-heads).
OutCheckpoint = Annotated[Path, typer.Option("--out", help="output checkpoint folder (config.json, weights)")]
FeaturesCache = Annotated[
    Path | None,
    typer.Option(help="keep the frozen network's features here (reused when present: same data)"),
]
Progress = Annotated[bool, typer.Option(help="show a progress bar")]


def imdetr(
    data: Annotated[Path, typer.Option("--data", help="dataset folder", exists=True, file_okay=False)],
    out: Annotated[Path, typer.Option("--out", help="output folder (checkpoint/, best/, metrics.json)")],
    epochs: Annotated[int, typer.Option(min=1, help="training epochs")] = 10,
    seed: Annotated[int, typer.Option(help="random seed")] = 0,
    batch_size: Annotated[int, typer.Option(min=1, help="samples per step")] = 16,
    lr: Annotated[float, typer.Option(min=0.0, help="learning rate (AdamW)")] = 3e-4,
    query_mode: Annotated[str, typer.Option(help="proposals | learned")] = "proposals",
    query_stats: Annotated[
        bool, typer.Option(help="proposal queries also read their box's colour, depth and size statistics")
    ] = False,
    precision: Annotated[str, typer.Option(help="auto | bf16 | fp32")] = "auto",
    cache_dir: Annotated[Path | None, typer.Option(help="persist frozen features here")] = None,
    text_augment: Annotated[
        float, typer.Option(min=0.0, max=1.0, help="share of samples per epoch given stray inserted words")
    ] = 0.3,
    resume: Annotated[bool, typer.Option("--resume", help="continue from OUT/checkpoint")] = False,
    stop_after: Annotated[
        int | None, typer.Option(min=1, help="end after this many epochs of the --epochs schedule")
    ] = None,
    progress: Annotated[bool, typer.Option(help="show a progress bar")] = True,
) -> None:
    """Train I-MDETR on a grounding dataset.

    Example:

        nametk train imdetr --data data/grounding --out runs/imdetr --epochs 10 --seed 0
    """
    from toolkit.model.config import IMDETRConfig, TrainConfig
    from toolkit.model.dataset_io import load_grounding_samples
    from toolkit.model.train import train_imdetr

    try:
        config = TrainConfig(
            model=IMDETRConfig(query_mode=query_mode, query_stats=query_stats),  # type: ignore[arg-type]
            epochs=epochs,
            batch_size=batch_size,
            lr=lr,
            precision=precision,  # type: ignore[arg-type]
            cache_dir=None if cache_dir is None else str(cache_dir),
            text_augment=text_augment,
        )
        train, val = load_grounding_samples(data)
        metrics = train_imdetr(
            train, val, config, out, seed=seed, progress=progress, resume=resume, stop_after_epochs=stop_after
        )
    except NametkError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=1) from exc
    val_metrics = metrics["val"]
    typer.echo(
        f"ICR {val_metrics.get('ICR', 0):.3f}  PR {val_metrics.get('PR', 0):.3f}  "
        f"BR {val_metrics.get('BR', 0):.3f}  ({metrics['epochs_run']} epochs, {metrics['precision']})"
    )


def roles(
    data: Annotated[
        Path,
        typer.Option("--data", help="dataset folder with named pick-and-place", exists=True, file_okay=False),
    ],
    out: OutCheckpoint,
    checkpoint: Annotated[
        Path | None,
        typer.Option(help="I-MDETR checkpoint to add the role head to (default: the shipped one)"),
    ] = None,
    epochs: Annotated[int, typer.Option(min=1, help="epochs over the cached phrases")] = 60,
    seed: Annotated[int, typer.Option(help="random seed")] = 0,
    features_cache: FeaturesCache = None,
    progress: Progress = True,
) -> None:
    """Train I-MDETR's role head (src or dst of every phrase, names too) with the rest frozen.

    The checkpoint's network runs once over the data's pick-and-place instructions (in eval mode,
    on RGB-D proposals); only the head is fitted on the cached phrase features. OUT is the same
    checkpoint with the head added (minutes on a CPU).

    Example:

        nametk train roles --data data/roles --out runs/roles --seed 0
    """
    from toolkit.model.checkpoint import DEFAULT_CHECKPOINT_DIR
    from toolkit.model.roles import train_roles
    from toolkit.model.text_features import HeadFitConfig

    record = train_roles(
        checkpoint or DEFAULT_CHECKPOINT_DIR,
        data,
        out,
        config=HeadFitConfig(epochs=epochs),
        seed=seed,
        progress=progress,
        features_cache=features_cache,
    )
    val = record["val_accuracy"]
    names = val.get("names", {})
    typer.echo(
        f"role accuracy on validation: {val.get('all', {}).get('rate', float('nan')):.1%} of "
        f"{val.get('all', {}).get('n', 0)} phrases, names {names.get('rate', float('nan')):.1%} of "
        f"{names.get('n', 0)} -> {out}"
    )


def text_heads(
    data: Annotated[
        Path,
        typer.Option("--data", help="dataset folder phrased as the heads should read", exists=True,
                     file_okay=False),
    ],
    out: OutCheckpoint,
    checkpoint: Annotated[
        Path | None,
        typer.Option(help="I-MDETR checkpoint whose text heads to fit again (default: the shipped one)"),
    ] = None,
    epochs: Annotated[int, typer.Option(min=1, help="epochs over the cached instructions")] = 6,
    seed: Annotated[int, typer.Option(help="random seed")] = 0,
    features_cache: FeaturesCache = None,
    progress: Progress = True,
) -> None:
    """Fit I-MDETR's text heads (instruction class, phrase tags) again with the rest frozen.

    Teaches the checkpoint new phrasings without training the network: it runs once over the
    data's instructions (in eval mode, on RGB-D proposals), and only the text heads, from their
    trained weights, are fitted on the cached text tokens. The boxes do not change. OUT is the
    same checkpoint with the fitted heads (minutes on a CPU).

    Example:

        nametk train text-heads --data data/text_heads --checkpoint runs/roles --out runs/text_heads
    """
    import dataclasses

    from toolkit.model.checkpoint import DEFAULT_CHECKPOINT_DIR
    from toolkit.model.text_heads import TEXT_HEADS_FIT, train_text_heads

    record = train_text_heads(
        checkpoint or DEFAULT_CHECKPOINT_DIR,
        data,
        out,
        config=dataclasses.replace(TEXT_HEADS_FIT, epochs=epochs),
        seed=seed,
        progress=progress,
        features_cache=features_cache,
    )
    before, after = record["val_accuracy_before"], record["val_accuracy"]
    typer.echo(
        f"validation ({after['class_all']['n']} instructions): class {before['class_all']['rate']:.1%} -> "
        f"{after['class_all']['rate']:.1%}, all tags right {before['tags_all']['rate']:.1%} -> "
        f"{after['tags_all']['rate']:.1%} -> {out}"
    )
