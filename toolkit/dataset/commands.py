"""CLI commands `nametk data generate | eval-set | import` (registered by toolkit/cli.py)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from toolkit.executor_options import ExecutorOption, RayAddressOption, WorkerOutputOption, chosen_backend

_WORKERS_HELP = "workers (1 = run in this process; default: one per core, or per CPU of the Ray cluster)"


def generate(
    out: Annotated[
        Path, typer.Option("--out", help="dataset directory (created, or resumed if it has a manifest)")
    ],
    scenes: Annotated[int | None, typer.Option("--scenes", help="number of scenes [default: 20]")] = None,
    per_scene: Annotated[
        int | None, typer.Option("--per-scene", help="instructions per scene [default: 25]")
    ] = None,
    seed: Annotated[int | None, typer.Option("--seed", help="dataset seed [default: 0]")] = None,
    views: Annotated[int | None, typer.Option("--views", help="views per scene, 1-4 [default: 4]")] = None,
    config: Annotated[
        Path | None,
        typer.Option(
            "--config", help="datagen TOML (e.g. pipelines/datagen.toml); options given here override it"
        ),
    ] = None,
    workers: Annotated[int | None, typer.Option("--workers", help=_WORKERS_HELP)] = None,
    executor: ExecutorOption = None,
    ray_address: RayAddressOption = None,
    worker_output: WorkerOutputOption = None,
    progress: Annotated[bool, typer.Option(help="show a progress bar")] = True,
) -> None:
    """Generate a training dataset: rendered scenes and their generated instructions.

    Re-running the same command after an interruption resumes it (with any executor).

    Example: nametk data generate --scenes 20 --per-scene 25 --out data/train --seed 0 --workers 2
    """
    from toolkit.dataset.config import DatagenConfig, DatagenRun, load_datagen_file
    from toolkit.dataset.generate import generate_dataset, with_overrides
    from toolkit.dataset.staging import staged_if
    from toolkit.executor import make_executor

    base, run = load_datagen_file(config) if config is not None else (DatagenConfig(), DatagenRun())
    chosen = with_overrides(base, scenes=scenes, per_scene=per_scene, seed=seed, views=views)
    backend = chosen_backend(executor, ray_address, default=run.backend)
    pool = make_executor(workers or run.workers or None, backend)
    with staged_if(pool, worker_output or run.worker_output) as runner:
        manifest = generate_dataset(chosen, out, executor=runner, progress=progress)
    counts = manifest.counts
    typer.echo(
        f"{out}: {counts.get('scenes', 0)} scenes, {counts.get('instructions', 0)} instructions "
        f"in {len(manifest.shards)} shards"
    )


def eval_set(
    out: Annotated[Path, typer.Option("--out", help="eval-set directory (created, or resumed)")],
    seed: Annotated[int, typer.Option("--seed", help="eval-set seed")] = 0,
    scenes: Annotated[int, typer.Option("--scenes", help="table scenes of 6-8 objects")] = 20,
    per_scene: Annotated[int, typer.Option("--per-scene", help="pick-and-place instructions per scene")] = 15,
    workers: Annotated[int | None, typer.Option("--workers", help=_WORKERS_HELP)] = None,
    executor: ExecutorOption = None,
    ray_address: RayAddressOption = None,
    worker_output: WorkerOutputOption = None,
    progress: Annotated[bool, typer.Option(help="show a progress bar")] = True,
) -> None:
    """Make the paper's evaluation set: both conditions (without / with naming) and the naming scenes.

    Example: nametk data eval-set --out data/eval --seed 0
    """
    from toolkit.dataset.eval_set import make_eval_set
    from toolkit.dataset.staging import staged_if
    from toolkit.executor import make_executor

    pool = make_executor(workers, chosen_backend(executor, ray_address))
    with staged_if(pool, worker_output or "") as runner:
        manifest = make_eval_set(
            out, seed=seed, scenes=scenes, per_scene=per_scene, executor=runner, progress=progress
        )
    for condition, cell in sorted(manifest.counts.get("by_condition", {}).items()):
        typer.echo(
            f"{condition}: {cell['instructions']} instructions; {cell['by_class']}; {cell['by_ambiguity']}"
        )


def import_(
    dataset: Annotated[
        Path,
        typer.Option(
            "--dataset", help="dataset whose scenes the instructions are about", exists=True, file_okay=False
        ),
    ],
    file: Annotated[
        Path, typer.Option("--file", help="instructions as CSV or JSONL", exists=True, dir_okay=False)
    ],
    out: Annotated[Path, typer.Option("--out", help="dataset to write (created, or appended to)")],
) -> None:
    """Import instructions written by people (e.g. collected in Label Studio) for existing scenes.

    Columns: scene_id, text; optional: instruction_class, spans (JSON list of
    {start, end, entity_type, object_index}), src_index, dst_index, ambiguity, view, condition.

    Example: nametk data import --dataset data/eval --file collected.csv --out data/eval-human
    """
    from toolkit.dataset.importer import import_instructions

    manifest = import_instructions(dataset, file, out_dir=out)
    typer.echo(
        f"{out}: {manifest.counts.get('instructions', 0)} instructions in {len(manifest.shards)} shards"
    )
