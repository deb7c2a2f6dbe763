"""A real one-node Ray cluster for the tests: `ray start --head --num-cpus 2`, stopped afterwards.

The head runs with `--block` in a session of its own, so stopping it is a
signal to that one process (it shuts its raylet, GCS and workers down), with
its process group killed if it does not; never `ray stop`, which would stop
every Ray on the machine. Its logs go to a temporary folder, not /tmp/ray
and not the repository. Ray 2.61 wants a token for every cluster: the
cluster and the tests' drivers share a fresh one through RAY_AUTH_TOKEN.
Ray resolves 127.0.0.1 to the machine's address for its own records; the
drivers connect through 127.0.0.1. One token per test process: Ray's client
reads it once.
"""

from __future__ import annotations

import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path

RAY_ENV = {"RAY_DISABLE_USAGE_STATS": "1"}
_TOKEN = secrets.token_hex(32)


@dataclass(frozen=True)
class RayCluster:
    address: str
    env: dict[str, str]  # what a driver process needs in its environment to join
    temp_dir: Path
    head_pid: int

    def worker_pids(self) -> list[int]:
        """The processes of the executors' actors (`TaskWorker`) on this cluster now."""
        import psutil

        found = []
        for proc in psutil.Process(self.head_pid).children(recursive=True):
            try:
                if proc.cmdline()[:1] and proc.cmdline()[0].startswith("ray::TaskWorker"):
                    found.append(proc.pid)
            except psutil.Error:
                continue  # it ended while we looked
        return found


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _ray_cli() -> str:
    script = Path(sys.executable).with_name("ray")
    return str(script) if script.exists() else "ray"


@contextmanager
def ray_cluster(cpus: int = 2, start_timeout_s: float = 120.0) -> Iterator[RayCluster]:
    """Start a head on a free port and yield how to reach it; always stopped at the end."""
    port = free_port()
    # Short: Ray's socket paths under it must fit in 107 bytes.
    temp_dir = Path(tempfile.mkdtemp(prefix="nametk-ray-", dir="/tmp"))
    env = {**RAY_ENV, "RAY_AUTH_TOKEN": _TOKEN}
    cmd = [
        _ray_cli(),
        "start",
        "--head",
        "--block",
        f"--num-cpus={cpus}",
        "--node-ip-address=127.0.0.1",
        f"--port={port}",
        f"--temp-dir={temp_dir}",
        "--include-dashboard=false",
        "--disable-usage-stats",
    ]
    log = (temp_dir / "head.log").open("wb")
    head = subprocess.Popen(
        cmd, stdout=log, stderr=subprocess.STDOUT, env={**os.environ, **env}, start_new_session=True
    )
    try:
        _wait_for_port(port, head, start_timeout_s, temp_dir / "head.log")
        yield RayCluster(address=f"127.0.0.1:{port}", env=env, temp_dir=temp_dir, head_pid=head.pid)
    finally:
        _stop(head)
        log.close()
        shutil.rmtree(temp_dir, ignore_errors=True)


def _wait_for_port(port: int, head: subprocess.Popen[bytes], timeout_s: float, log: Path) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if head.poll() is not None:
            raise RuntimeError(f"ray start exited with {head.returncode}:\n{log.read_text(errors='replace')}")
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            return
        except OSError:
            time.sleep(0.2)
    raise RuntimeError(f"the Ray head did not listen on port {port} within {timeout_s} s")


def _stop(head: subprocess.Popen[bytes]) -> None:
    if head.poll() is None:
        head.send_signal(signal.SIGTERM)
        with suppress(subprocess.TimeoutExpired):
            head.wait(timeout=30)
    with suppress(ProcessLookupError):
        os.killpg(head.pid, signal.SIGKILL)  # whatever of its group is left
    head.wait()
