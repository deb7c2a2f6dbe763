"""`nametk logs ...`: look at, check and salvage trial recordings (MCAP)."""

from __future__ import annotations

import datetime as dt
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from toolkit.errors import RecordingError

if TYPE_CHECKING:
    from toolkit.recording.info import RunInfo

ExistingPath = Annotated[Path, typer.Argument(help="A trial .mcap file or a run directory.", exists=True)]


def info(path: ExistingPath) -> None:
    """Summarise a trial file or a run directory.

    For a file: its metadata, topics with counts and rates, duration and outcome. For a run
    directory: trials by kind, condition and status, success rates and bytes (from trials.parquet).

    Example: nametk logs info runs/demo/trials/t0000.mcap
    """
    from toolkit.recording.info import run_info, trial_info

    if path.is_dir():
        _print_run(run_info(path))
        return
    t = trial_info(path)
    md = t.metadata
    typer.echo(f"{t.path}  {t.size_bytes / 1e6:.2f} MB  schema v{md.get('schema_version')}")
    typer.echo(
        f"  trial {md.get('trial_id')}  run {md.get('run_id')}  {md.get('kind')} / {md.get('condition')}  "
        f"instruction {md.get('instruction_id')}"
    )
    typer.echo(f"  toolkit {md.get('toolkit_version')}  commit {md.get('git_commit')}")
    if t.recovered:
        typer.echo(
            f"  RECOVERED from {md.get('recovered_from', '?')} (cut short: the end of the trial is missing)"
        )
    start = dt.datetime.fromtimestamp(t.start_ns / 1e9, dt.UTC).isoformat(timespec="milliseconds")
    typer.echo(f"  start {start}  duration {t.duration_s:.2f} s")
    typer.echo(f"  {'topic':<30} {'schema':<28} {'count':>6} {'rate':>9}")
    for topic in t.topics:
        rate = f"{topic.rate_hz:.1f} Hz" if topic.rate_hz is not None else "-"
        typer.echo(f"  {topic.topic:<30} {topic.schema_name:<28} {topic.count:>6} {rate:>9}")
    if t.outcome is None:
        typer.echo("  outcome: none (the trial did not finish)")
    else:
        typer.echo(f"  outcome: success={t.outcome.get('success')}  reason={t.outcome.get('reason')!r}")


def _print_run(r: RunInfo) -> None:
    typer.echo(f"{r.path}  {r.trials} trials  {r.total_bytes / 1e6:.1f} MB of trial files")
    if not r.indexed:
        typer.echo("  (no trials.parquet index: listing the files)")
        for f in r.files:
            typer.echo(f"  {f.name}  {f.stat().st_size / 1e6:.2f} MB")
        return
    typer.echo(f"  {'kind':<14} {'condition':<16} {'status':<12} {'trials':>6}")
    for (kind, condition, status), n in sorted(r.counts.items()):
        typer.echo(f"  {kind:<14} {condition:<16} {status:<12} {n:>6}")
    for (kind, condition), rate in sorted(r.success.items()):
        typer.echo(f"  success {kind} / {condition}: {rate}")


def verify(path: ExistingPath) -> None:
    """Check that a trial file, or every trial of a run directory, is complete and consistent.

    Prints one line per file with its problems; exits 1 if any file (or the run's index) fails.

    Example: nametk logs verify runs/demo
    """
    from toolkit.recording.verify import verify_path

    results = verify_path(path)
    width = max(len(str(r.path)) for r in results)
    for r in results:
        n = sum(r.counts.values())
        typer.echo(f"{'ok  ' if r.ok else 'FAIL'}  {r.path!s:<{width}}  {n:>6} messages")
        for problem in r.problems:
            typer.echo(f"        - {problem}")
    failed = sum(not r.ok for r in results)
    typer.echo(f"{len(results) - failed} passed, {failed} failed")
    if failed:
        raise RecordingError(f"{failed} of {len(results)} failed verification")


def recover(
    src: Annotated[
        Path, typer.Argument(help="The truncated (or any) trial .mcap.", exists=True, dir_okay=False)
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="The recovered file to write (not the source).")],
    force: Annotated[bool, typer.Option(help="Replace --out if it exists.")] = False,
) -> None:
    """Salvage a killed trial's file into a new, finished, indexed MCAP.

    Everything readable before the break is kept; the metadata gets recovered=true.

    Example: nametk logs recover runs/demo/trials/t0003.mcap --out runs/demo/recovered/t0003.mcap
    """
    from toolkit.recording.recover import recover as recover_file

    r = recover_file(src, out, overwrite=force)
    state = "the source was complete" if r.source_complete else r.stopped
    typer.echo(f"recovered {r.messages} messages on {len(r.topics)} topics into {r.dst} ({state})")
    attachments = ", ".join(r.attachments) or "none"
    typer.echo(f"  metadata {'kept' if r.metadata_survived else 'LOST'}; attachments: {attachments}")
    for topic, n in sorted(r.topics.items()):
        typer.echo(f"  {topic:<30} {n:>6}")
