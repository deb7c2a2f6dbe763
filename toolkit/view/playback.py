"""Trials to Rerun recordings, one at a time: `trial_sources` lists what to show (a trial file,
or a run's trials from `RUN/trials.parquet`), `play` streams each into a recording of its own.

One trial is open at a time and its recording is flushed and disconnected before the next
starts, so memory stays flat in the number of trials (`bench/bench_view.py` measures it). A
file that cannot be read is reported in `PlayReport.failed`, with the RecordingError's message
(which names the file), and the other trials still go through.

Each recording: an application id that names its layout, whose blueprint is sent with the first
recording of that id (`toolkit/view/blueprint.py` says why), the recording's name
`"{trial_id} · {condition} · {outcome}"`, the recording's start time = the trial's first message.
"""

from __future__ import annotations

import logging
import uuid
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

from toolkit.errors import RecordingError

if TYPE_CHECKING:
    import rerun as rr

    from toolkit.recording.reader import TrialLog
    from toolkit.view.rerun_log import LoggedTrial, TrialHeader
    from toolkit.view.serve import RerunProcess

log = logging.getLogger(__name__)

RUN_INDEX = "trials.parquet"
TRIALS_DIR = "trials"
# How long a trial's recording may take to reach a viewer before we let go of it.
FLUSH_TIMEOUT_S = 30.0


@dataclass(frozen=True)
class TrialSource:
    """One trial file to show; `status` is the run index's ("finished", "interrupted"...) or "file"."""

    path: Path
    trial_id: str
    status: str = "file"


def trial_sources(path: str | Path) -> list[TrialSource]:
    """The trials under `path`: the file itself, or a run directory's trials in the order of its
    index (`trials.parquet`: columns `trial_id`, `file` relative to the run, `status`), or, without
    an index, its `trials/*.mcap` by name. Raises RecordingError for anything else."""
    p = Path(path)
    if p.is_file():
        return [TrialSource(p, p.stem)]
    if not p.is_dir():
        raise RecordingError(f"{p}: no such trial file or run directory")
    index = p / RUN_INDEX
    if not index.is_file():
        files = sorted((p / TRIALS_DIR).glob("*.mcap"))
        if not files:
            raise RecordingError(f"{p}: no {RUN_INDEX} and no {TRIALS_DIR}/*.mcap: not a run directory")
        return [TrialSource(f, f.stem, "unindexed") for f in files]
    import pandas as pd

    try:
        table = pd.read_parquet(index, columns=None)
    except (OSError, ValueError) as exc:
        raise RecordingError(f"{index}: cannot read the run index: {exc}") from exc
    if "file" not in table.columns:
        raise RecordingError(f"{index}: no 'file' column: not a run index")
    out = []
    for row in table.itertuples(index=False):
        file = getattr(row, "file", None)
        if not isinstance(file, str) or not file:
            continue
        trial_id = str(getattr(row, "trial_id", "") or Path(file).stem)
        out.append(TrialSource(p / file, trial_id, str(getattr(row, "status", "") or "?")))
    return out


@dataclass
class PlayReport:
    """What `play` did: the trials logged (source, header, what was sent) and those that failed
    (source, error message naming the file)."""

    logged: list[tuple[TrialSource, TrialHeader, LoggedTrial]] = field(default_factory=list)
    failed: list[tuple[TrialSource, str]] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.failed


class Sink(Protocol):
    """Where recordings go: `attach` a new recording before anything is logged to it, `detach` it
    after it was flushed and disconnected."""

    def attach(self, rec: rr.RecordingStream, header: TrialHeader) -> None: ...

    def detach(self, rec: rr.RecordingStream) -> None: ...


OnTrial = Callable[[TrialSource, "TrialHeader | None", "str | None"], None]


def play(
    sources: Iterable[TrialSource],
    sink: Sink,
    *,
    point_stride: int | None = None,
    on_trial: OnTrial | None = None,
) -> PlayReport:
    """Stream every source into a recording of its own.

    `sink` gets every recording before anything is logged to it and after it was disconnected
    (`GrpcSink`, `RrdPipe`); `on_trial(source, header, error)` is called after
    each trial: its header (None when the file could not be opened) and the error (None when it
    went through).
    """
    from toolkit.recording.reader import open_trial
    from toolkit.view.rerun_log import DEFAULT_POINT_STRIDE, read_header

    report = PlayReport()
    stride = DEFAULT_POINT_STRIDE if point_stride is None else point_stride
    blueprints_sent: set[str] = set()
    for source in sources:
        error: str | None = None
        header: TrialHeader | None = None
        try:
            trial = open_trial(source.path)
            header = read_header(trial)
        except RecordingError as exc:
            error = str(exc)
        else:
            try:
                report.logged.append(
                    (source, header, _play_one(trial, header, sink, stride, blueprints_sent))
                )
            except RecordingError as exc:
                error = str(exc)
        if error is not None:
            log.warning("%s", error)
            report.failed.append((source, error))
        if on_trial is not None:
            on_trial(source, header, error)
    return report


def _play_one(
    trial: TrialLog, header: TrialHeader, sink: Sink, stride: int, blueprints_sent: set[str]
) -> LoggedTrial:
    import rerun as rr

    from toolkit.view.blueprint import application_id, trial_blueprint
    from toolkit.view.rerun_log import log_trial

    # send_properties=False: the SDK would name the start time "now"; the trial's own is sent below.
    app = application_id(header)
    rec = rr.RecordingStream(app, recording_id=uuid.uuid4(), send_properties=False)
    sink.attach(rec, header)
    try:
        rec.send_recording_name(header.label)
        if header.start_time_ns:
            rec.send_recording_start_time_nanos(header.start_time_ns)
        if app not in blueprints_sent:
            rec.send_blueprint(trial_blueprint(header), make_active=True, make_default=True)
            blueprints_sent.add(app)
        try:
            return log_trial(rec, trial, header, point_stride=stride)
        except RecordingError as exc:
            rec.send_recording_name(f"{header.label} · INCOMPLETE")
            raise RecordingError(f"{exc} (the recording {header.trial_id!r} holds what came before)") from exc
    finally:
        rec.flush()
        rec.disconnect()
        sink.detach(rec)
        # The SDK keeps a dropped recording (and what it logged) until orphans are cleaned up:
        # without this, memory grew ~4 MB per trial (1.8 GB after 300 trials, measured).
        del rec
        rr.bindings.flush_and_cleanup_orphaned_recordings()


# ---- where the recordings go ---------------------------------------------------------------------


class GrpcSink:
    """Every recording to a Rerun gRPC proxy (a viewer, the web viewer)."""

    def __init__(self, url: str) -> None:
        self.url = url

    def attach(self, rec: rr.RecordingStream, header: TrialHeader) -> None:
        rec.connect_grpc(self.url)

    def detach(self, rec: rr.RecordingStream) -> None:
        # Deliver and let go now: a stream still connected when the viewer stops (Ctrl-C) would try
        # to flush into a closed socket at exit and hold the process up.
        rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
        rec.disconnect()


class RrdPipe:
    """Every recording as an rrd stream (`RecordingStream.binary_stream`) into a receiver's stdin
    (`serve.receiver`), one trial's bytes at a time."""

    def __init__(self, receiver: RerunProcess) -> None:
        self.receiver = receiver
        self._streams: dict[int, rr.BinaryStream] = {}

    def attach(self, rec: rr.RecordingStream, header: TrialHeader) -> None:
        import rerun as rr

        self._streams[id(rec)] = rr.binary_stream(rec)

    def detach(self, rec: rr.RecordingStream) -> None:
        data = self._streams.pop(id(rec)).read(flush=True)
        if data:
            self.receiver.write(data)


def save_rrd(
    sources: list[TrialSource],
    path: str | Path,
    *,
    point_stride: int | None = None,
    on_trial: OnTrial | None = None,
) -> PlayReport:
    """Write the recordings of `sources` into one `.rrd` file at `path` (replaced if it exists).

    Rerun 0.46's SDK writes one recording per file; its CLI's `rerun - --save FILE` appends any
    number of rrd streams from stdin into one file with a footer (`toolkit/view/serve.py` lists
    what else was tried). Each trial's recording is encoded in this process and written to that
    receiver before the next trial starts: memory stays flat on both sides.
    """
    from toolkit.view import serve

    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.unlink(missing_ok=True)
    with serve.receiver(out).start() as proc:
        report = play(sources, RrdPipe(proc), point_stride=point_stride, on_trial=on_trial)
        proc.finish()
    return report


def spawn_viewer(
    sources: list[TrialSource],
    *,
    grpc_port: int = 9876,
    point_stride: int | None = None,
    on_trial: OnTrial | None = None,
) -> PlayReport:
    """Send the recordings to Rerun's native viewer on 127.0.0.1:`grpc_port`: the one already
    listening there, or a new one, started in a session of its own and left open for the user."""
    from toolkit.view import serve

    if serve.port_is_open(grpc_port):
        url = f"rerun+http://{serve.LOOPBACK}:{grpc_port}/proxy"
        return play(sources, GrpcSink(url), point_stride=point_stride, on_trial=on_trial)
    with serve.native_viewer(grpc_port=grpc_port).start() as proc:
        try:
            report = play(sources, GrpcSink(proc.proxy_url), point_stride=point_stride, on_trial=on_trial)
        except RuntimeError as exc:  # the SDK's "connection severed": the viewer died after it listened
            raise proc.exited_error() or exc from exc
        if (error := proc.exited_error()) is not None:
            raise error
        proc.detach()
    return report
