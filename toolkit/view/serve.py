"""Rerun's own binary as a child process: the web viewer (`--serve`), the native viewer
(`--spawn`), and the receiver that writes many recordings into one `.rrd` (`--save` of a run).

Measured with rerun-sdk 0.46.1, and why this module does what it does:

- `.venv/bin/rerun` is a Python wrapper that runs `rerun_cli/rerun` as *its* child; killing the
  wrapper leaves the real server running. We start the real binary directly (`rerun_binary`),
  in a session of its own, and stop its whole process group (SIGTERM, then SIGKILL).
- Rerun binds every interface (`--bind 0.0.0.0`) unless told otherwise; every child here gets
  `--bind 127.0.0.1`, which applies to the gRPC port and the web viewer's HTTP port alike.
- A child in its own session does not see the terminal's Ctrl-C; the command catches it (and
  SIGTERM) and stops the child, so nothing is left running. A SIGKILLed `nametk` cannot stop
  it: kill the process group printed by `--serve` in that case.
- Several recordings in one `.rrd`: Rerun 0.46's SDK writes one recording per file sink, and
  neither concatenated files (their footers break `rerun.chunk.RrdReader`) nor `rerun rrd merge`
  (it holds the whole input in memory) nor `rerun rrd route` (it panics on footered input) fit a
  large run. `rerun - --save FILE` does: it decodes any number of rrd streams from its stdin and
  appends every message to one stream, which it finishes (with its footer: `rerun rrd verify`
  passes) and exits when stdin closes; each recording's `binary_stream()` is written to it
  (`receiver`, `RerunProcess.write`, `RerunProcess.finish`). Even reading stdin, it also opens
  a gRPC port (0.0.0.0:9876 by default, and only once data comes): it gets `--bind 127.0.0.1`
  and a free port too. Its memory grows by about 0.4 MB a trial (the per-chunk index it keeps
  for the footer; `bench/bench_view.py`), against ~1.4 MB of .rrd a trial. Before this, a
  gRPC-fed `rerun --save FILE` was tried: it never ends by itself, writes no footer, and
  nothing tells when it has written the last message it got (a test lost a recording's last
  message under load).
- Rerun's CLI writes its config and analytics under the home directory (XDG dirs); the child
  inherits this process's environment, so tests point HOME and XDG_* at a temporary directory.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import TracebackType
from urllib.parse import quote

from toolkit.errors import NametkError

log = logging.getLogger(__name__)

_ANSI = re.compile(r"\x1b\[[0-9;]*m")

LOOPBACK = "127.0.0.1"
DEFAULT_WEB_PORT = 9090
START_TIMEOUT_S = 60.0
STOP_TIMEOUT_S = 10.0


class ViewerError(NametkError):
    """Rerun's viewer, web server or receiver could not be found, started or reached."""


def rerun_binary() -> Path:
    """The real `rerun` executable shipped in rerun-sdk's `rerun_cli` package (or $RERUN_CLI_PATH,
    which the wrapper honours too), never the Python wrapper."""
    override = os.environ.get("RERUN_CLI_PATH")
    if override:
        path = Path(override)
    else:
        try:
            import rerun_cli
        except ImportError as exc:
            raise ViewerError("rerun-sdk is not installed (pip install 'rerun-sdk>=0.46,<0.47')") from exc
        path = Path(rerun_cli.__file__).parent / ("rerun.exe" if sys.platform.startswith("win") else "rerun")
    if not path.is_file():
        raise ViewerError(f"no rerun binary at {path} (reinstall rerun-sdk)")
    return path


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((LOOPBACK, 0))
        return int(s.getsockname()[1])


def port_is_open(port: int, *, host: str = LOOPBACK, timeout_s: float = 0.5) -> bool:
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            return True
    except OSError:
        return False


class RerunProcess:
    """The rerun binary running `args` (plus `--bind 127.0.0.1 --port grpc_port`) as a child in a
    session of its own; a context manager that stops it on exit unless `detach()` was called.

    `start()` returns once the gRPC port (and `wait_ports`) accept connections, and raises
    ViewerError (with the child's last output) when the child exits first or does not answer within
    `timeout_s`; with `stdin=True` (a receiver) it returns at once and `write` feeds the child.
    """

    def __init__(
        self,
        args: list[str],
        *,
        grpc_port: int | None = None,
        wait_ports: tuple[int, ...] = (),
        stdin: bool = False,
        what: str = "rerun",
    ) -> None:
        self.grpc_port = grpc_port or free_port()
        # A receiver reading stdin opens its gRPC port only once data comes: nothing to wait for.
        self.wait_ports = () if stdin else (self.grpc_port, *wait_ports)
        self.args = [str(rerun_binary()), "--bind", LOOPBACK, "--port", str(self.grpc_port), *args]
        self.what = what
        self.stdin = stdin
        self._log_dir = tempfile.TemporaryDirectory(prefix="nametk-rerun-")
        self.log_path = Path(self._log_dir.name) / "rerun.log"
        self._proc: subprocess.Popen[bytes] | None = None
        self._detached = False

    @property
    def pid(self) -> int | None:
        return self._proc.pid if self._proc else None

    @property
    def proxy_url(self) -> str:
        """The gRPC URL that SDKs connect to (`RecordingStream.connect_grpc`)."""
        return f"rerun+http://{LOOPBACK}:{self.grpc_port}/proxy"

    def start(self, *, timeout_s: float = START_TIMEOUT_S) -> RerunProcess:
        busy = [p for p in self.wait_ports if port_is_open(p)]
        if busy:
            raise ViewerError(
                f"{LOOPBACK} port {', '.join(map(str, busy))} is already in use (choose another)"
            )
        log.info("starting %s", " ".join(self.args))
        with open(self.log_path, "wb") as out:
            self._proc = subprocess.Popen(
                self.args,
                stdin=subprocess.PIPE if self.stdin else subprocess.DEVNULL,
                stdout=out,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        deadline = time.monotonic() + timeout_s
        while not all(port_is_open(p) for p in self.wait_ports):
            if self._proc.poll() is not None:
                raise ViewerError(
                    f"{self.what} exited with code {self._proc.returncode} before it listened on "
                    f"{LOOPBACK} port {', '.join(map(str, self.wait_ports))}: {self.output_tail()}"
                )
            if time.monotonic() > deadline:
                self.stop()
                raise ViewerError(
                    f"{self.what} did not listen on {LOOPBACK} port {', '.join(map(str, self.wait_ports))} "
                    f"within {timeout_s:.0f} s"
                )
            time.sleep(0.05)
        return self

    def running(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def exited_error(self) -> ViewerError | None:
        """The error to raise when the child has exited (None while it runs): its code and last lines."""
        if self._proc is None or self._proc.poll() is None:
            return None
        return ViewerError(f"{self.what} exited with code {self._proc.returncode}: {self.output_tail()}")

    def output_tail(self, n_lines: int = 4) -> str:
        """The child's last lines of output (colour codes removed)."""
        try:
            text = self.log_path.read_text(errors="replace")
        except OSError:
            return "(no output)"
        lines = [_ANSI.sub("", line).strip() for line in text.splitlines() if line.strip()]
        return " | ".join(lines[-n_lines:]) or "(no output)"

    def write(self, data: bytes) -> None:
        """Feed the child's stdin (a receiver started with `stdin=True`)."""
        assert self._proc is not None and self._proc.stdin is not None, "started with stdin=True"
        try:
            self._proc.stdin.write(data)
        except (BrokenPipeError, ValueError) as exc:
            raise ViewerError(f"{self.what} stopped reading: {self.output_tail()}") from exc

    def finish(self, *, timeout_s: float = 600.0) -> None:
        """Close the child's stdin and wait for it to exit by itself (a receiver writing its file);
        ViewerError when it fails or takes longer than `timeout_s`."""
        assert self._proc is not None and self._proc.stdin is not None, "started with stdin=True"
        with contextlib.suppress(BrokenPipeError):
            self._proc.stdin.close()
        try:
            code = self._proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.stop()
            raise ViewerError(f"{self.what} did not finish within {timeout_s:.0f} s") from None
        if code != 0:
            raise ViewerError(f"{self.what} failed with exit code {code}: {self.output_tail()}")

    def detach(self) -> None:
        """Leave the child running after this object closes (a viewer the user keeps open)."""
        self._detached = True

    def stop(self, *, timeout_s: float = STOP_TIMEOUT_S) -> None:
        """SIGTERM to the child's process group, SIGKILL if it is still there after `timeout_s`.
        Harmless when already stopped."""
        proc = self._proc
        if proc is None:
            return
        if proc.stdin is not None and not proc.stdin.closed:
            with contextlib.suppress(BrokenPipeError):
                proc.stdin.close()
        if proc.poll() is not None:
            return
        for sig in (signal.SIGTERM, signal.SIGKILL):
            try:
                os.killpg(proc.pid, sig)
            except ProcessLookupError:
                break
            try:
                proc.wait(timeout=timeout_s)
                break
            except subprocess.TimeoutExpired:
                log.warning("%s (pid %d) ignored %s", self.what, proc.pid, sig.name)

    def close(self) -> None:
        if not self._detached:
            self.stop()
            self._log_dir.cleanup()

    def __enter__(self) -> RerunProcess:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def web_viewer(*, web_port: int = DEFAULT_WEB_PORT, grpc_port: int | None = None) -> RerunProcess:
    """The web viewer and its gRPC proxy, both on 127.0.0.1 (not started: call `start()`)."""
    return RerunProcess(
        ["--serve-web", "--web-viewer-port", str(web_port)],
        grpc_port=grpc_port,
        wait_ports=(web_port,),
        what="rerun's web viewer",
    )


def web_url(process: RerunProcess, web_port: int) -> str:
    """The address to open in a browser: the served viewer, told where its data comes from."""
    return f"http://{LOOPBACK}:{web_port}/?url={quote(process.proxy_url, safe='')}"


def native_viewer(*, grpc_port: int | None = None) -> RerunProcess:
    """Rerun's native viewer, listening for recordings on 127.0.0.1 (not started)."""
    return RerunProcess([], grpc_port=grpc_port, what="rerun's viewer")


def receiver(save_path: Path, *, grpc_port: int | None = None) -> RerunProcess:
    """A viewer-less rerun that writes the rrd streams fed to its stdin (`write`) into one file at
    `save_path`, finished when `finish` closes stdin (not started)."""
    return RerunProcess(
        ["-", "--save", str(save_path)], grpc_port=grpc_port, stdin=True, what="rerun's receiver"
    )
