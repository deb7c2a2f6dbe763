"""A real Label Studio for the annotate tests, started once per session, and what they push.

The server starts on a copy of an initialised data dir (`.cache/label-studio/<version>/`,
ignored by git): the first session on a machine makes it (a fresh start migrates SQLite, 36-80 s),
later ones copy it and start in seconds. Its document root is the session's temporary folder, so
every run and dataset the tests make can be served. Annotators join as people do, through the
invite link, and work with tokens of their own.
"""

from __future__ import annotations

import json
import re
import shutil
import socket
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest

from toolkit.annotate.connection import Connection, connect
from toolkit.annotate.credentials import CREDENTIALS_FILE, Credentials, read_credentials
from toolkit.annotate.server import LabelStudioServer, ServerConfig, label_studio_executable

CACHE = Path(__file__).resolve().parents[2] / ".cache" / "label-studio"
LABEL_STUDIO_VERSION = "1.23.2"
PASSWORD = "annotator-pass-1234"


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def prepared_data_dir() -> Path:
    """The initialised data dir every session copies (made once per machine and version)."""
    template = CACHE / LABEL_STUDIO_VERSION
    if (template / "READY").is_file():
        return template
    if template.exists():
        shutil.rmtree(template)
    staging = template.with_name(template.name + ".tmp")
    if staging.exists():
        shutil.rmtree(staging)
    config = ServerConfig(data_dir=staging, port=free_port(), files_root=staging)
    with LabelStudioServer(config) as server:
        server.start()
    (staging / "server.log").unlink(missing_ok=True)
    (staging / "READY").write_text(LABEL_STUDIO_VERSION, encoding="utf-8")
    staging.rename(template)
    return template


@dataclass(frozen=True)
class LabelStudioSession:
    server: LabelStudioServer
    data_dir: Path
    files_root: Path
    credentials: Credentials

    @property
    def credentials_file(self) -> Path:
        return self.data_dir / CREDENTIALS_FILE


@pytest.fixture(scope="session")
def label_studio(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LabelStudioSession]:
    label_studio_executable()  # a clear failure when .ci/setup has not installed it
    data_dir = tmp_path_factory.mktemp("label-studio") / "data"
    shutil.copytree(prepared_data_dir(), data_dir)
    (data_dir / "READY").unlink()
    files_root = tmp_path_factory.getbasetemp()
    config = ServerConfig(data_dir=data_dir, port=free_port(), files_root=files_root)
    with LabelStudioServer(config) as server:
        server.start()
        yield LabelStudioSession(server, data_dir, files_root, read_credentials(data_dir / CREDENTIALS_FILE))


@pytest.fixture(scope="session")
def admin(label_studio: LabelStudioSession) -> Connection:
    return connect(label_studio.credentials)


def sign_up(url: str, invite_url: str, email: str) -> str:
    """Sign up through the invite link as a person does in the browser; the new user's API token."""
    with httpx.Client(follow_redirects=False, timeout=60) as browser:
        page = browser.get(invite_url)
        csrf = re.search(r'name="csrfmiddlewaretoken" value="([^"]+)"', page.text)
        assert csrf, "no sign-up form at the invite link"
        answer = browser.post(
            invite_url,
            data={"csrfmiddlewaretoken": csrf.group(1), "email": email, "password": PASSWORD},
            headers={"Referer": invite_url},
        )
        assert answer.status_code == 302, f"sign-up of {email} failed ({answer.status_code})"
        token = browser.get(f"{url}/api/current-user/token")
        token.raise_for_status()
        return str(token.json()["token"])


@pytest.fixture(scope="session")
def annotators(label_studio: LabelStudioSession, admin: Connection) -> list[Connection]:
    """Two annotators with accounts and tokens of their own."""
    invite = admin.invite_url()
    out = []
    for email in ("ana@example.org", "ben@example.org"):
        token = sign_up(admin.url, invite, email)
        out.append(connect(Credentials(url=admin.url, token=token)))
    return out


@pytest.fixture(scope="session")
def recorded_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny recorded run (the trial tests' naming case: name the cola can Bob, put Bob on the tray)."""
    from tests.trials.conftest import PIPELINE_TEXT, run_named
    from toolkit.sim.catalog import default_catalog
    from toolkit.trials.index import write_index
    from toolkit.trials.pipeline import parse_pipeline

    run_dir, _ = run_named(
        tmp_path_factory.mktemp("recorded"),
        parse_pipeline(PIPELINE_TEXT, source="test.toml"),
        default_catalog(),
        shown="cola_can",
    )
    write_index(run_dir)
    return run_dir


# Texts in several scripts, with characters outside the Basic Multilingual Plane (emoji, a CJK
# extension-B ideograph) before the phrases, so code points and UTF-16 units differ there.
MULTILINGUAL = [
    ("Поставь 🦔 Ёжика на 木の皿, пожалуйста", "🦔 Ёжика", "木の皿"),
    ("ضع 🍎 التفاحة في 𠀋盒子 الآن", "🍎 التفاحة", "𠀋盒子"),
]


@pytest.fixture(scope="session")
def eval_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A one-scene eval set (4 views) of the paper's protocol."""
    from toolkit.dataset.eval_set import make_eval_set
    from toolkit.executor import SerialExecutor

    out = tmp_path_factory.mktemp("evalset") / "eval"
    with SerialExecutor() as executor:
        make_eval_set(out, seed=11, scenes=1, per_scene=2, executor=executor, progress=False)
    return out


@pytest.fixture(scope="session")
def multilingual_dataset(tmp_path_factory: pytest.TempPathFactory, eval_set: Path) -> Path:
    """Instructions in Cyrillic, Arabic and CJK with emoji, imported for the eval set's table scene."""
    from toolkit.dataset.importer import import_instructions
    from toolkit.dataset.reader import open_dataset

    dataset = open_dataset(eval_set)
    scene = next(s for s in dataset.scene_ids if dataset.scene_row(s)["kind"] == "table")
    rows = []
    for k, (text, src, dst) in enumerate(MULTILINGUAL):
        spans = [
            {
                "start": text.index(src),
                "end": text.index(src) + len(src),
                "entity_type": "src",
                "object_index": 0,
            },
            {
                "start": text.index(dst),
                "end": text.index(dst) + len(dst),
                "entity_type": "dst",
                "object_index": 1,
            },
        ]
        rows.append(
            {
                "scene_id": scene,
                "text": text,
                "spans": spans,
                "src_index": 0,
                "dst_index": 1,
                "instruction_id": f"ml-{k}",
                "view": "front",
                "condition": "without_naming",
            }
        )
    folder = tmp_path_factory.mktemp("multilingual")
    file = folder / "rows.jsonl"
    file.write_text("".join(json.dumps(r, ensure_ascii=False) + "\n" for r in rows), encoding="utf-8")
    import_instructions(eval_set, file, out_dir=folder / "data")
    return folder / "data"
