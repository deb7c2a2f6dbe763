"""`nametk run`: a pipeline file's naming and manipulation trials, recorded into a run folder."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from toolkit.executor_options import ExecutorOption, RayAddressOption, chosen_backend


def run(
    pipeline: Annotated[Path, typer.Argument(help="pipeline file (TOML), e.g. pipelines/demo.toml")],
    out: Annotated[Path, typer.Option("--out", help="run folder (created; an existing one is resumed)")],
    workers: Annotated[
        int | None, typer.Option(help="workers (default: the pipeline's [run] workers)")
    ] = None,
    executor: ExecutorOption = None,
    ray_address: RayAddressOption = None,
    progress: Annotated[bool, typer.Option(help="show a progress bar")] = True,
) -> None:
    """Run a pipeline's trials and record each one into MCAP (`RUN/trials/<trial>.mcap`, `trials.parquet`).

    Running again into the same folder resumes: finished trials are skipped and
    interrupted ones run again (their partial recordings are kept in
    `trials/interrupted/`).

    Example:

        nametk run pipelines/demo.toml --out runs/demo --workers 2
    """
    from toolkit.trials.pipeline import load_pipeline
    from toolkit.trials.run import run_pipeline

    loaded = load_pipeline(pipeline)
    backend = chosen_backend(executor, ray_address, default=loaded.run.backend)
    summary = run_pipeline(loaded, out, workers=workers, backend=backend, progress=progress)
    typer.echo(summary_text(summary.run_dir))
    typer.echo(
        f"{summary.finished}/{summary.planned} trials finished ({summary.skipped} before this call) "
        f"in {summary.wall_s:.0f} s; run folder {summary.run_dir}"
    )


def summary_text(run_dir: Path) -> str:
    """Success rates by condition and kind (k/n, 95% Wilson interval), and with vs without naming on
    the same instructions (paired: McNemar's exact test and a bootstrap interval)."""
    from toolkit.evaluate.metrics import paired_by_subset
    from toolkit.evaluate.statistics import Rate
    from toolkit.trials.index import read_index

    table = read_index(run_dir)
    finished = table[table["status"] == "finished"]
    lines = ["SR by condition and trial kind:"]
    for (condition, kind), group in finished.groupby(["condition", "kind"], sort=False):
        lines.append(f"  {condition:<16} {kind:<13} {Rate.of(group['success'])}")
        if kind == "manipulation":
            ambiguous = group[group["ambiguity"] != "unambiguous"]
            lines.append(f"  {'':<16} {'  ambiguous':<13} {Rate.of(ambiguous['success'])}")
    paired = paired_by_subset(finished, ("all", "ambiguous"))
    if paired:
        lines.append("with vs without naming, the same instructions:")
        lines += [f"  {label:<10} {comparison}" for label, comparison in paired.items()]
    failed = finished[~finished["success"].astype(bool)]
    if len(failed):
        lines.append("failures by reason:")
        for (condition, kind), group in failed.groupby(["condition", "kind"], sort=False):
            counts = ", ".join(f"{reason} {n}" for reason, n in group["reason"].value_counts().items())
            lines.append(f"  {condition:<16} {kind:<13} {counts}")
    return "\n".join(lines)
