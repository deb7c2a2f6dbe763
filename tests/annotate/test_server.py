"""`nametk annotate serve` and `stop` as a user runs them: a child process on 127.0.0.1 that stops cleanly."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from tests.annotate.conftest import free_port, prepared_data_dir
from toolkit.annotate.credentials import read_credentials
from toolkit.annotate.server import healthy, read_state

NAMETK = Path(sys.executable).parent / "nametk"


def test_serve_waits_for_health_and_stop_ends_it(tmp_path: Path) -> None:
    data = tmp_path / "data"
    shutil.copytree(prepared_data_dir(), data)
    (data / "READY").unlink()
    port = free_port()
    log = (tmp_path / "serve.out").open("w")
    serve = subprocess.Popen(
        [
            str(NAMETK),
            "annotate",
            "serve",
            "--port",
            str(port),
            "--data-dir",
            str(data),
            "--files-root",
            str(tmp_path),
        ],
        stdout=log,
        stderr=subprocess.STDOUT,
        cwd=tmp_path,
        env={**os.environ, "NO_COLOR": "1"},
    )
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and "stop with Ctrl-C" not in (tmp_path / "serve.out").read_text():
            assert serve.poll() is None, (tmp_path / "serve.out").read_text()
            time.sleep(0.5)
        url = f"http://127.0.0.1:{port}"
        assert healthy(url)
        state = read_state(data)
        assert state is not None and state["url"] == url
        stopped = subprocess.run(
            [str(NAMETK), "annotate", "stop", "--data-dir", str(data)],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert stopped.returncode == 0 and f"pid {state['pid']}" in stopped.stdout
        assert serve.wait(timeout=60) == 0
        assert not healthy(url)
        assert read_state(data) is None
    finally:
        if serve.poll() is None:
            serve.terminate()
            serve.wait(timeout=60)
        log.close()
    output = (tmp_path / "serve.out").read_text()
    creds = read_credentials(data / "credentials.json")
    assert creds.token not in output and creds.password not in output
    assert f"Label Studio is up at http://127.0.0.1:{port}" in output
