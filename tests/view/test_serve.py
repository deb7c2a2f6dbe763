"""`nametk view --serve`: Rerun's web viewer on 127.0.0.1 only, stopped with its child on Ctrl-C or
SIGTERM; the child-process helpers."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

from toolkit.view import serve

LISTEN = "0A"


def _nametk() -> list[str]:
    script = Path(sys.executable).with_name("nametk")
    return [str(script)] if script.exists() else [sys.executable, "-c", "from toolkit.cli import app; app()"]


def _listening(port: int) -> list[str]:
    """The local addresses (hex, as /proc/net/tcp[6] writes them) of sockets listening on `port`."""
    found = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as f:
            for line in f.readlines()[1:]:
                fields = line.split()
                address, hex_port = fields[1].split(":")
                if int(hex_port, 16) == port and fields[3] == LISTEN:
                    found.append(address)
    return found


def _real_rerun_dirs() -> list[Path]:
    """Where Rerun keeps its config and analytics under the user's real home (not the test's HOME)."""
    import pwd

    home = Path(pwd.getpwuid(os.getuid()).pw_dir)
    return [home / ".config" / "rerun", home / ".local" / "share" / "rerun", home / ".cache" / "rerun"]


def _written_since(started: float, folders: list[Path]) -> list[Path]:
    # Rerun writes its config only where analytics are on (not under CI=true): check the real home
    # stayed untouched rather than that the temporary one was used.
    return [f for folder in folders if folder.exists() for f in [folder, *folder.rglob("*")]
            if f.stat().st_mtime >= started]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.mark.parametrize("stop_with", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_serve_answers_on_loopback_and_leaves_nothing_running(
    stop_with: signal.Signals, recorded_trial: Path
) -> None:
    started = time.time()
    port = serve.free_port()
    proc = subprocess.Popen(
        [*_nametk(), "view", str(recorded_trial), "--serve", "--port", str(port)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    child = grpc = None
    try:
        assert proc.stdout is not None and proc.stderr is not None
        url = proc.stdout.readline().strip()  # "...: 1 trial"
        url = proc.stdout.readline().strip()
        assert url.startswith(f"serving Rerun's web viewer at http://127.0.0.1:{port}/?url=rerun%2Bhttp"), url
        match = re.search(r"rerun pid (\d+), gRPC on 127\.0\.0\.1:(\d+)", proc.stderr.readline())
        assert match, "the child's pid and gRPC port are printed"
        child, grpc = int(match[1]), int(match[2])
        while " served; Ctrl-C" not in (line := proc.stdout.readline()):
            assert line, "nametk exited before serving"
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=30) as page:
            assert page.status == 200 and b"<html" in page.read(4096).lower()
        for p in (port, grpc):
            assert _listening(p) == ["0100007F"], f"port {p} listens on 127.0.0.1 only"
        os.kill(proc.pid, stop_with)
        # Drain both pipes while waiting: Rerun's SDK logs to stderr as its streams close, and a child
        # blocked on a full pipe would look like one that ignored the signal.
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, (out, err[-2000:])
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert child is not None and not _alive(child), "the rerun child is gone"
    assert not _listening(port) and not _listening(grpc)
    assert not _written_since(started, _real_rerun_dirs()), "Rerun wrote under the real home directory"


def test_a_busy_port_is_refused_before_anything_starts() -> None:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        busy = s.getsockname()[1]
        with pytest.raises(serve.ViewerError, match=f"port {busy} is already in use"):
            serve.web_viewer(web_port=busy).start()


def test_a_child_that_dies_at_start_is_reported_with_its_output() -> None:
    process = serve.RerunProcess(["--no-such-flag"], what="rerun with a bad flag")
    with pytest.raises(serve.ViewerError, match="rerun with a bad flag exited with code") as info:
        process.start()
    assert "--no-such-flag" in str(info.value)
    process.close()
    process.close()  # closing twice is harmless


def test_the_receiver_finishes_its_file_when_its_input_ends(tmp_path: Path) -> None:
    out = tmp_path / "empty.rrd"
    with serve.receiver(out).start() as proc:
        proc.finish(timeout_s=120)
        assert not proc.running()
    started = time.monotonic()
    proc.close()
    assert time.monotonic() - started < 5


def test_the_real_binary_is_used_not_the_wrapper() -> None:
    binary = serve.rerun_binary()
    assert binary.parent.name == "rerun_cli" and binary.name == "rerun"
    with open(binary, "rb") as f:
        assert f.read(4) == b"\x7fELF", "a native executable, not the Python wrapper script"


def test_spawn_sends_to_a_viewer_already_listening(recorded_trial: Path) -> None:
    from toolkit.view.playback import spawn_viewer, trial_sources

    # A headless gRPC server stands in for an open viewer: `--spawn` connects instead of starting one.
    with serve.RerunProcess(["--serve-grpc"], what="rerun's gRPC server").start() as server:
        report = spawn_viewer(trial_sources(recorded_trial), grpc_port=server.grpc_port)
        assert report.ok and len(report.logged) == 1
        assert server.running()


def test_spawn_without_a_display_is_a_clear_error(
    recorded_trial: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from typer.testing import CliRunner

    from toolkit.cli import app

    for name in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"):
        monkeypatch.delenv(name, raising=False)
    port = serve.free_port()
    result = CliRunner().invoke(app, ["view", str(recorded_trial), "--spawn", "--grpc-port", str(port)])
    assert result.exit_code == 1
    assert "rerun's viewer exited with code" in result.output and "DISPLAY" in result.output
    assert not _listening(port)
