"""CLI command ``nametk train matcher`` (registered by the CLI module)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def matcher(
    out: Annotated[Path, typer.Option("--out", help="output folder (matcher.safetensors, matcher.json)")],
    seed: Annotated[int, typer.Option(help="random seed (data and training)")] = 0,
    scenes: Annotated[int, typer.Option(min=1, help="sim scenes to render crops from")] = 300,
    variants: Annotated[int, typer.Option(min=1, help="colour variants per catalog object")] = 6,
    near_variants: Annotated[int, typer.Option(min=0, help="more variants per object with a nearby "
                                               "colour (a look-alike's)")] = 0,
    steps: Annotated[int, typer.Option(min=1, help="training steps")] = 700,
    batch_size: Annotated[int, typer.Option(min=2, help="crops per step")] = 96,
    lr: Annotated[float, typer.Option(min=0.0, help="peak learning rate (AdamW, one-cycle)")] = 3e-3,
    workers: Annotated[int, typer.Option(min=1, help="rendering processes")] = 2,
    occlude: Annotated[float, typer.Option(min=0.0, max=1.0, help="share of training crops cut to a "
                                           "partly hidden object")] = 0.0,
    tint: Annotated[float, typer.Option(min=0.0, max=1.0, help="light colour in training renders: each "
                                        "channel scaled down by up to this much")] = 0.0,
    precision: Annotated[str, typer.Option(help="auto | bf16 | fp32")] = "auto",
    resume: Annotated[bool, typer.Option("--resume", help="continue from OUT/state.safetensors")] = False,
    progress: Annotated[bool, typer.Option(help="show a progress bar")] = True,
) -> None:
    """Train the few-shot matcher's ArcFace crop embedding on rendered sim crops.

    Example:

        nametk train matcher --out runs/matcher --seed 0
    """
    from rich.console import Console

    from toolkit.matcher.dataset import CropDataConfig
    from toolkit.matcher.train import MatcherTrainConfig, train_matcher

    config = MatcherTrainConfig(
        data=CropDataConfig(n_scenes=scenes, variants=variants, near_variants=near_variants, workers=workers,
                            tint=tint),
        steps=steps, batch_size=batch_size, lr=lr, precision=precision, occlude_share=occlude,
    )
    result = train_matcher(config, out, seed=seed, progress=progress, resume=resume)
    Console().print(
        f"matcher checkpoint in {result.checkpoint_dir}: {result.n_crops} crops of "
        f"{result.n_identities} identities, held-out crop identification {result.val_accuracy:.1%}, "
        f"data {result.data_wall_s:.0f} s + training {result.train_wall_s:.0f} s"
    )
