"""Where the Label Studio URL and token come from, and the 0600 file that keeps them.

Order: the environment (`NAMETK_LS_URL`, `NAMETK_LS_TOKEN`) wins over the credentials file
(`<data dir>/credentials.json`, written by `nametk annotate serve`, or one a user writes for
their own server). The token is never an option on the command line (it would show in the
process list and the shell history), never printed and never logged: `Credentials` hides it
in its repr, and errors pass through `redact`. The token may be a legacy API token or a personal
access token (a JWT refresh token); the SDK tells them apart.
"""

from __future__ import annotations

import json
import os
import stat
from dataclasses import dataclass, field, replace
from pathlib import Path

from toolkit.errors import AnnotationError

ENV_URL = "NAMETK_LS_URL"
ENV_TOKEN = "NAMETK_LS_TOKEN"
CREDENTIALS_FILE = "credentials.json"
DEFAULT_URL = "http://127.0.0.1:8080"


@dataclass(frozen=True)
class Credentials:
    """A Label Studio server and how to sign in to it; `username` / `password` only for the admin
    of a server `nametk annotate serve` made (the browser sign-in)."""

    url: str
    token: str = field(repr=False)
    username: str = ""
    password: str = field(default="", repr=False)

    def secrets(self) -> tuple[str, ...]:
        return tuple(s for s in (self.token, self.password) if s)


def redact(text: str, secrets: tuple[str, ...]) -> str:
    """`text` with every secret replaced by `***`."""
    for secret in secrets:
        if secret:
            text = text.replace(secret, "***")
    return text


def write_credentials(path: Path, credentials: Credentials) -> None:
    """Write the file with mode 0600 from its creation on (never readable by others, not even briefly)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    if tmp.exists():
        tmp.unlink()
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as handle:
        json.dump(
            {
                "url": credentials.url,
                "token": credentials.token,
                "username": credentials.username,
                "password": credentials.password,
            },
            handle,
            indent=1,
        )
    os.replace(tmp, path)


def read_credentials(path: Path) -> Credentials:
    """Read a credentials file; AnnotationError when it is missing, malformed, or readable by others."""
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise AnnotationError(
            f"no credentials file {path}: start a server with `nametk annotate serve`, or give "
            f"{ENV_URL} and {ENV_TOKEN}, or write that file (mode 0600) with url and token"
        ) from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise AnnotationError(
            f"{path} is readable by others (mode {stat.S_IMODE(mode):04o}); "
            f"it holds a token: chmod 600 {path}"
        )
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
        return Credentials(
            url=str(raw.get("url") or DEFAULT_URL),
            token=str(raw["token"]),
            username=str(raw.get("username", "")),
            password=str(raw.get("password", "")),
        )
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise AnnotationError(
            f"{path} is not a credentials file (JSON with url and token): {type(exc).__name__}"
        ) from None


def resolve_credentials(*, url: str | None, credentials_file: Path | None) -> Credentials:
    """The credentials a command uses: `url` (an option), then the environment, then the file.

    The file is read only when the environment does not give a token.
    """
    env_url, env_token = os.environ.get(ENV_URL), os.environ.get(ENV_TOKEN)
    if env_token:
        base = Credentials(url=env_url or DEFAULT_URL, token=env_token)
    elif credentials_file is None:
        raise AnnotationError(f"no Label Studio token: set {ENV_TOKEN} or give a credentials file")
    else:
        base = read_credentials(credentials_file)
        if env_url:
            base = replace(base, url=env_url)
    return replace(base, url=(url or base.url).rstrip("/"))
