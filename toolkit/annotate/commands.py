"""CLI commands `nametk annotate serve | stop | push | pull | agreement | invite` (registered by
toolkit/cli.py). Every command but serve and stop talks to the server at --url (default: the one
`serve` made, from its credentials file) with the token from NAMETK_LS_TOKEN or that file."""

from __future__ import annotations

import json
import signal
from pathlib import Path
from types import FrameType
from typing import Annotated

import typer

from toolkit.annotate.credentials import CREDENTIALS_FILE
from toolkit.annotate.server import DEFAULT_DATA_DIR, DEFAULT_PORT

UrlOption = Annotated[
    str | None,
    typer.Option("--url", help="Label Studio URL (default: the local server's, from its credentials file)"),
]
CredentialsOption = Annotated[
    Path,
    typer.Option(
        "--credentials",
        help="credentials file (JSON: url, token; mode 0600); NAMETK_LS_TOKEN / NAMETK_LS_URL override it",
    ),
]
DEFAULT_CREDENTIALS = DEFAULT_DATA_DIR / CREDENTIALS_FILE
CollectOption = Annotated[
    bool,
    typer.Option(
        "--collect", help="the collection project (people write instructions for a dataset's scenes)"
    ),
]


def _connect(url: str | None, credentials: Path):  # type: ignore[no-untyped-def]
    from toolkit.annotate.connection import connect
    from toolkit.annotate.credentials import resolve_credentials

    return connect(resolve_credentials(url=url, credentials_file=credentials))


def serve(
    port: Annotated[int, typer.Option("--port", help="port on 127.0.0.1")] = DEFAULT_PORT,
    data_dir: Annotated[
        Path, typer.Option("--data-dir", help="Label Studio's data (SQLite, media, credentials)")
    ] = (DEFAULT_DATA_DIR),
    files_root: Annotated[
        Path | None,
        typer.Option(
            "--files-root",
            help="the folder whose files the browser may load (default: the working directory)",
        ),
    ] = None,
) -> None:
    """Start a local Label Studio (headless, SQLite, 127.0.0.1) and keep it running until Ctrl-C or
    `nametk annotate stop`. The admin's password and API token are made at the first start and kept
    in DATA_DIR/credentials.json (mode 0600); they are never printed.

    Example: nametk annotate serve --port 8080 --data-dir .label-studio
    """
    from toolkit.annotate.connection import connect
    from toolkit.annotate.server import LabelStudioServer, ServerConfig

    config = ServerConfig(data_dir=data_dir, port=port, files_root=(files_root or Path.cwd()).resolve())

    def _stop(signum: int, frame: FrameType | None) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, _stop)
    try:
        with LabelStudioServer(config) as server:
            credentials = server.start()
            typer.echo(f"Label Studio is up at {server.url} (pid {server.pid}; data in {data_dir})")
            typer.echo(
                f"  sign in as {credentials.username}; password and token: {data_dir / CREDENTIALS_FILE}"
            )
            typer.echo(f"  annotators sign up at {connect(credentials).invite_url()}")
            typer.echo(f"  files served from {config.files_root}")
            typer.echo("  stop with Ctrl-C or `nametk annotate stop`")
            try:
                code = server.wait()
                typer.echo(f"Label Studio stopped (exit {code})")
            except KeyboardInterrupt:
                typer.echo("stopping Label Studio")
    finally:
        signal.signal(signal.SIGTERM, previous)


def stop(
    data_dir: Annotated[
        Path, typer.Option("--data-dir", help="the data dir `serve` was given")
    ] = DEFAULT_DATA_DIR,
) -> None:
    """Stop the Label Studio that `nametk annotate serve` started on DATA_DIR.

    Example: nametk annotate stop --data-dir .label-studio
    """
    from toolkit.annotate.server import stop_server

    pid = stop_server(data_dir)
    typer.echo(f"stopped Label Studio (pid {pid})" if pid else f"no Label Studio was running on {data_dir}")


def push(
    source: Annotated[
        Path, typer.Argument(help="a run folder (nametk run) or a dataset", exists=True, file_okay=False)
    ],
    collect: CollectOption = False,
    per_scene: Annotated[
        int, typer.Option("--per-scene", help="with --collect: instructions asked per scene")
    ] = 1,
    files_root: Annotated[
        Path | None,
        typer.Option(
            "--files-root",
            help="the server's document root (default: the local server's, else the working directory)",
        ),
    ] = None,
    url: UrlOption = None,
    credentials: CredentialsOption = DEFAULT_CREDENTIALS,
    progress: Annotated[bool, typer.Option(help="show a progress bar")] = True,
) -> None:
    """Push a run's trials (or a dataset's instructions) as Label Studio tasks, with the system's
    reading as predictions to correct; --collect pushes a dataset's scenes for people to write
    instructions. Pushing again updates and never duplicates.

    Example: nametk annotate push runs/demo
    """
    from toolkit.annotate.push import push as push_source
    from toolkit.annotate.server import read_state

    state = read_state(DEFAULT_DATA_DIR) or {}
    root = files_root or Path(str(state.get("files_root") or Path.cwd()))
    report = push_source(
        _connect(url, credentials),
        source,
        kind="collection" if collect else "review",
        files_root=root,
        per_scene=per_scene,
        progress=progress,
    )
    typer.echo(
        f"{report.project_title!r}: {report.created} new, {report.updated} updated, "
        f"{report.unchanged} unchanged tasks; {report.predictions} predictions added -> {report.project_url}"
    )


def pull(
    source: Annotated[
        Path, typer.Argument(help="the run folder or dataset that was pushed", exists=True, file_okay=False)
    ],
    collect: CollectOption = False,
    out: Annotated[
        Path | None, typer.Option("--out", help="annotations folder (default: annotations/<name>)")
    ] = None,
    url: UrlOption = None,
    credentials: CredentialsOption = DEFAULT_CREDENTIALS,
) -> None:
    """Pull the annotations of a pushed run or dataset into annotations/<name>/: pixel boxes, Python
    character offsets, one revision log per annotator; nothing pulled before is lost. With --collect,
    also collected.jsonl for `nametk data import`.

    Example: nametk annotate pull runs/demo --out annotations/demo
    """
    from toolkit.annotate.pull import default_out
    from toolkit.annotate.pull import pull as pull_source

    target = out or default_out(source)
    report = pull_source(
        _connect(url, credentials), source, kind="collection" if collect else "review", out_dir=target
    )
    typer.echo(
        f"{report.annotations} annotations of {report.tasks} tasks by {len(report.annotators)} annotator(s): "
        f"{report.new} new, {report.revised} revised, {report.unchanged} unchanged -> {target}"
    )
    if report.collected is not None:
        typer.echo(f"{report.collected_rows} collected instructions -> {report.collected}")
        typer.echo(
            f"  import them: nametk data import --dataset {source} --file {report.collected} --out DIR"
        )
        for line in report.skipped:
            typer.secho(f"  skipped {line}", err=True, fg=typer.colors.YELLOW)


def agreement(
    run_dir: Annotated[Path, typer.Argument(help="the run folder (or dataset) whose annotations to compare")],
    annotations: Annotated[
        Path | None, typer.Option("--annotations", help="annotations folder (default: annotations/<name>)")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print JSON")] = False,
) -> None:
    """Agreement between annotators: Cohen's kappa (two) or Fleiss' kappa (more) for class and
    ambiguity, span F1, box IoU.

    Example: nametk annotate agreement runs/demo
    """
    from toolkit.annotate.agreement import agreement as compute
    from toolkit.annotate.agreement import agreement_lines
    from toolkit.annotate.pull import default_out
    from toolkit.annotate.store import read_store

    result = compute(read_store(annotations or default_out(run_dir)))
    typer.echo(json.dumps(result.to_dict(), indent=1) if as_json else "\n".join(agreement_lines(result)))


def invite(url: UrlOption = None, credentials: CredentialsOption = DEFAULT_CREDENTIALS) -> None:
    """Print the link annotators sign up with (each then has an account and token of their own).

    Example: nametk annotate invite
    """
    typer.echo(_connect(url, credentials).invite_url())
