"""`nametk view`: recorded trials in Rerun (a file, a viewer, or the web viewer on 127.0.0.1)."""

from __future__ import annotations

import signal
import time
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Annotated

import typer

from toolkit.errors import NametkError, RecordingError

if TYPE_CHECKING:
    from toolkit.view.playback import PlayReport, TrialSource
    from toolkit.view.rerun_log import TrialHeader


def view(
    path: Annotated[Path, typer.Argument(help="A run directory or one trial's .mcap.", exists=True)],
    save: Annotated[
        Path | None,
        typer.Option("--save", help="Write the recordings into this .rrd (replaced if it exists)."),
    ] = None,
    spawn: Annotated[
        bool, typer.Option("--spawn", help="Open them in Rerun's viewer (the default).")
    ] = False,
    serve: Annotated[
        bool, typer.Option("--serve", help="Serve Rerun's web viewer on 127.0.0.1 until Ctrl-C.")
    ] = False,
    port: Annotated[int, typer.Option(help="The web viewer's HTTP port (--serve).")] = 9090,
    grpc_port: Annotated[
        int | None,
        typer.Option(
            help="The gRPC port recordings go to (--serve: a free one; --spawn: 9876, Rerun's default)."
        ),
    ] = None,
    point_stride: Annotated[
        int, typer.Option(min=1, help="Keep every Nth depth pixel (both directions) in the point clouds.")
    ] = 4,
) -> None:
    """Play recorded trials in Rerun: one recording per trial, named by its trial id, condition and
    outcome, laid out by a blueprint (the instruction's view, the other views, 3D, plots, text).

    Shows each camera's RGB, depth (DepthImage, meter 1000), Pinhole under its exact pose, a point
    cloud in the world frame, the true and the predicted boxes (by entity type, labelled with the
    phrase and its score), the instruction, I-MDETR's class and the outcome as text, the matcher's
    scores and the joint states as time series, the end effector, and the filmed execution, all on
    the recording's `log_time` timeline. A trial file that cannot be read is reported and the others
    still go through (exit code 1). `.rrd` files are tied to a Rerun version: archive the MCAP.

    Example:

        nametk view runs/demo --save runs/demo/trials.rrd

        nametk view runs/demo --serve --port 9090

        nametk view runs/demo/trials/e0000-p00.mcap --spawn
    """
    from toolkit.view import playback

    if sum((save is not None, spawn, serve)) > 1:
        raise NametkError("choose one of --save, --spawn and --serve")
    sources = playback.trial_sources(path)
    typer.echo(f"{path}: {len(sources)} trial{'' if len(sources) == 1 else 's'}")
    if save is not None:
        report = playback.save_rrd(sources, save, point_stride=point_stride, on_trial=_echo_trial)
        size = save.stat().st_size / 1e6 if save.exists() else 0.0
        typer.echo(f"wrote {_recordings(len(report.logged))} into {save} ({size:.1f} MB)")
        _finish(report)
        return
    if not serve:
        report = playback.spawn_viewer(
            sources, grpc_port=grpc_port or 9876, point_stride=point_stride, on_trial=_echo_trial
        )
        typer.echo(f"sent {_recordings(len(report.logged))} to Rerun's viewer")
        _finish(report)
        return
    _serve(sources, port=port, grpc_port=grpc_port, point_stride=point_stride)


def _serve(sources: list[TrialSource], *, port: int, grpc_port: int | None, point_stride: int) -> None:
    """Serve until Ctrl-C or SIGTERM (both raise KeyboardInterrupt here), then stop rerun's process
    group; the trials are sent after the URL is printed, so the viewer can be opened at once."""
    from toolkit.view import playback
    from toolkit.view import serve as serving

    # Our own handler for both: a library loaded on the way (Rerun's SDK) may replace Python's
    # default SIGINT handler, and Ctrl-C must still stop the viewer.
    previous = {sig: signal.signal(sig, _interrupt) for sig in (signal.SIGINT, signal.SIGTERM)}
    report: PlayReport | None = None
    try:
        with serving.web_viewer(web_port=port, grpc_port=grpc_port).start() as proc:
            typer.echo(f"serving Rerun's web viewer at {serving.web_url(proc, port)}")
            typer.echo(f"  (rerun pid {proc.pid}, gRPC on 127.0.0.1:{proc.grpc_port})", err=True)
            sink = playback.GrpcSink(proc.proxy_url)
            report = playback.play(sources, sink, point_stride=point_stride, on_trial=_echo_trial)
            typer.echo(f"{_recordings(len(report.logged))} served; Ctrl-C stops the viewer")
            while proc.running():
                time.sleep(0.2)
            raise serving.ViewerError(f"rerun's web viewer stopped by itself: {proc.output_tail()}")
    except KeyboardInterrupt:
        typer.echo("stopped")
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if report is not None:
        _finish(report)


def _recordings(n: int) -> str:
    return f"{n} recording{'' if n == 1 else 's'}"


def _interrupt(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def _echo_trial(source: TrialSource, header: TrialHeader | None, error: str | None) -> None:
    if error is None:
        typer.echo(f"  ok    {header.label if header else source.trial_id}")
    else:
        typer.echo(f"  FAIL  {source.trial_id}: {error}")


def _finish(report: PlayReport) -> None:
    if report.failed:
        names = ", ".join(str(source.path) for source, _ in report.failed)
        raise RecordingError(
            f"{len(report.failed)} of {len(report.failed) + len(report.logged)} trials failed: {names}"
        )
