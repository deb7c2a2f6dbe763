"""A local Label Studio: `nametk annotate serve` starts it, `nametk annotate stop` stops it.

Label Studio lives in a virtual environment of its own (`.venv-labelstudio`, made by `.ci/setup`;
`$NAMETK_LABEL_STUDIO` names another `label-studio` executable): it pins a Django stack the
toolkit does not need, and the toolkit talks to it through `label-studio-sdk` only.

The server is started headless, all by environment (Label Studio 1.23.2, measured): SQLite in the
data dir (`LABEL_STUDIO_BASE_DATA_DIR`, else it writes under the home directory), the admin made at
the first start from `LABEL_STUDIO_USERNAME` / `_PASSWORD` with the legacy token
`LABEL_STUDIO_USER_TOKEN` (applied only when the user is made, and only accepted when
`LABEL_STUDIO_ENABLE_LEGACY_API_TOKEN` is on at that start), sign-up only through an invite link,
local-files serving from one document root, no analytics, no version check, and empty Sentry DSNs
(a set-but-unsupported Sentry option crashes the start). It binds 127.0.0.1. The admin's
credentials are made at random at the first start and kept in `<data dir>/credentials.json`
(mode 0600); the data dir is mode 0700, since Label Studio's own database holds the token too.
A fresh data dir takes 36-80 s to migrate; a restart on it a few seconds.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import secrets
import signal
import socket
import subprocess
import time
import urllib.error
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType

from toolkit.annotate.credentials import (
    CREDENTIALS_FILE,
    Credentials,
    read_credentials,
    redact,
    write_credentials,
)
from toolkit.errors import AnnotationError

log = logging.getLogger(__name__)

DEFAULT_DATA_DIR = Path(".label-studio")
DEFAULT_PORT = 8080
STATE_FILE = "server.json"
LOG_FILE = "server.log"
ENV_EXECUTABLE = "NAMETK_LABEL_STUDIO"
ADMIN_USERNAME = "admin@nametk.local"
START_TIMEOUT_S = 240.0
STOP_TIMEOUT_S = 30.0
LOOPBACK = "127.0.0.1"
# The checkout's Label Studio environment, made by .ci/setup.
DEFAULT_VENV = Path(__file__).resolve().parent.parent.parent / ".venv-labelstudio"


@dataclass(frozen=True)
class ServerConfig:
    """A local server: its data dir (SQLite, media, credentials), port, and the folder whose files
    it may serve to the browser (`files_root`: runs and datasets to push must lie under it)."""

    data_dir: Path = DEFAULT_DATA_DIR
    port: int = DEFAULT_PORT
    files_root: Path = field(default_factory=Path.cwd)

    @property
    def url(self) -> str:
        return f"http://{LOOPBACK}:{self.port}"


def label_studio_executable() -> Path:
    override = os.environ.get(ENV_EXECUTABLE)
    path = Path(override) if override else DEFAULT_VENV / "bin" / "label-studio"
    if not path.is_file():
        raise AnnotationError(
            f"no Label Studio at {path}: `bash .ci/setup` installs it into {DEFAULT_VENV} "
            f"(or set {ENV_EXECUTABLE} to a label-studio executable)"
        )
    return path


def server_credentials(config: ServerConfig) -> Credentials:
    """The admin's credentials for this data dir, made at random the first time (mode 0600)."""
    path = config.data_dir / CREDENTIALS_FILE
    if path.exists():
        found = read_credentials(path)
        if found.url != config.url:
            found = Credentials(config.url, found.token, found.username, found.password)
            write_credentials(path, found)
        return found
    made = Credentials(
        url=config.url,
        token=secrets.token_hex(20),  # the legacy token's shape: 40 hex digits
        username=ADMIN_USERNAME,
        password=secrets.token_urlsafe(18),
    )
    write_credentials(path, made)
    return made


def server_env(config: ServerConfig, credentials: Credentials) -> dict[str, str]:
    env = dict(os.environ)
    env.update(
        {
            "LABEL_STUDIO_BASE_DATA_DIR": str(config.data_dir.resolve()),
            "LABEL_STUDIO_USERNAME": credentials.username,
            "LABEL_STUDIO_PASSWORD": credentials.password,
            "LABEL_STUDIO_USER_TOKEN": credentials.token,
            "LABEL_STUDIO_ENABLE_LEGACY_API_TOKEN": "true",
            "LABEL_STUDIO_DISABLE_SIGNUP_WITHOUT_LINK": "true",
            "LABEL_STUDIO_LOCAL_FILES_SERVING_ENABLED": "true",
            "LABEL_STUDIO_LOCAL_FILES_DOCUMENT_ROOT": str(config.files_root.resolve()),
            "COLLECT_ANALYTICS": "false",
            "LATEST_VERSION_CHECK": "false",
            "SENTRY_DSN": "",
            "FRONTEND_SENTRY_DSN": "",
        }
    )
    return env


def healthy(url: str, timeout_s: float = 2.0) -> bool:
    """Label Studio's /health answers 200 at `url`."""
    try:
        with urllib.request.urlopen(f"{url}/health", timeout=timeout_s) as response:
            return bool(response.status == 200)
    except (urllib.error.URLError, OSError, ValueError):
        return False


def _port_taken(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.settimeout(0.5)
        return sock.connect_ex((LOOPBACK, port)) == 0


class LabelStudioServer:
    """A Label Studio child process in a session of its own; `start()` returns once /health
    answers, `stop()` sends SIGTERM to its process group (SIGKILL after STOP_TIMEOUT_S). Closing
    twice is harmless; it stops only the process it started."""

    def __init__(self, config: ServerConfig, *, executable: Path | None = None) -> None:
        self.config = config
        self._executable = executable
        self._process: subprocess.Popen[bytes] | None = None
        self.credentials: Credentials | None = None

    @property
    def url(self) -> str:
        return self.config.url

    @property
    def pid(self) -> int | None:
        return None if self._process is None else self._process.pid

    def start(self, *, timeout_s: float = START_TIMEOUT_S) -> Credentials:
        executable = self._executable or label_studio_executable()
        if _port_taken(self.config.port):
            raise AnnotationError(
                f"port {self.config.port} on {LOOPBACK} is in use (another Label Studio? `nametk annotate "
                f"stop`, or --port)"
            )
        data_dir = self.config.data_dir
        data_dir.mkdir(parents=True, exist_ok=True)
        data_dir.chmod(0o700)
        credentials = server_credentials(self.config)
        self.credentials = credentials
        with open(data_dir / LOG_FILE, "ab") as log_file:
            self._process = subprocess.Popen(
                [
                    str(executable),
                    "start",
                    "--no-browser",
                    "--internal-host",
                    LOOPBACK,
                    "-p",
                    str(self.config.port),
                ],
                env=server_env(self.config, credentials),
                cwd=str(data_dir),
                stdin=subprocess.DEVNULL,
                stdout=log_file,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        self._wait_healthy(timeout_s, credentials)
        _write_state(
            data_dir,
            {
                "pid": self._process.pid,
                "url": self.url,
                "port": self.config.port,
                "files_root": str(self.config.files_root.resolve()),
            },
        )
        log.info("Label Studio is up at %s (pid %d)", self.url, self._process.pid)
        return credentials

    def _wait_healthy(self, timeout_s: float, credentials: Credentials) -> None:
        assert self._process is not None
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self._process.poll() is not None:
                tail = redact(_log_tail(self.config.data_dir), credentials.secrets())
                self._process = None
                raise AnnotationError(f"Label Studio exited at start; the end of its log:\n{tail}")
            if healthy(self.url):
                return
            time.sleep(0.5)
        self.stop()
        raise AnnotationError(f"Label Studio did not answer {self.url}/health within {timeout_s:.0f} s")

    def wait(self) -> int:
        """Block until the server exits; its exit code."""
        assert self._process is not None
        return self._process.wait()

    def stop(self) -> None:
        process, self._process = self._process, None
        if process is None:
            return
        if process.poll() is None:
            _signal_group(process.pid, signal.SIGTERM)
            try:
                process.wait(timeout=STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                _signal_group(process.pid, signal.SIGKILL)
                process.wait()
        state = read_state(self.config.data_dir)
        if state is not None and state.get("pid") == process.pid:
            (self.config.data_dir / STATE_FILE).unlink(missing_ok=True)

    def close(self) -> None:
        self.stop()

    def __enter__(self) -> LabelStudioServer:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop()


def _signal_group(pid: int, sig: signal.Signals) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pid, sig)


def _log_tail(data_dir: Path, lines: int = 15) -> str:
    try:
        text = (data_dir / LOG_FILE).read_text(encoding="utf-8", errors="replace")
    except OSError:
        return "(no log)"
    return "\n".join(text.splitlines()[-lines:])


def _write_state(data_dir: Path, state: dict[str, object]) -> None:
    tmp = data_dir / (STATE_FILE + ".tmp")
    tmp.write_text(json.dumps(state), encoding="utf-8")
    os.replace(tmp, data_dir / STATE_FILE)


def read_state(data_dir: Path) -> dict[str, object] | None:
    """What `serve` recorded of the running server (pid, url, port, files_root), or None."""
    try:
        raw = json.loads((data_dir / STATE_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return raw if isinstance(raw, dict) else None


def _is_label_studio(pid: int) -> bool:
    try:
        return b"label-studio" in Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return False


def stop_server(data_dir: Path, *, timeout_s: float = STOP_TIMEOUT_S) -> int | None:
    """Stop the server `serve` started on `data_dir` (SIGTERM to its process group, SIGKILL after
    `timeout_s`); its pid, or None when none was running (a stale record is removed)."""
    state = read_state(data_dir)
    if state is None:
        return None
    pid = int(str(state.get("pid", 0)))
    (data_dir / STATE_FILE).unlink(missing_ok=True)
    if pid <= 0 or not _is_label_studio(pid):
        return None
    _signal_group(pid, signal.SIGTERM)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and _is_label_studio(pid):
        time.sleep(0.2)
    if _is_label_studio(pid):
        _signal_group(pid, signal.SIGKILL)
    return pid
