"""Server down, a wrong token, a malformed export: clear errors, and nothing lost locally."""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import pytest
from typer.testing import CliRunner

from tests.annotate.conftest import LabelStudioSession, free_port
from toolkit.annotate.connection import Connection
from toolkit.annotate.credentials import Credentials, read_credentials, resolve_credentials, write_credentials
from toolkit.annotate.push import find_project
from toolkit.annotate.results import review_result
from toolkit.annotate.schema import LabeledSpan, ReviewLabel
from toolkit.cli import app
from toolkit.errors import AnnotationError

runner = CliRunner()


def _write(path: Path, url: str, token: str) -> Path:
    write_credentials(path, Credentials(url=url, token=token))
    return path


def test_no_server_at_the_url_is_a_clear_error(tmp_path: Path, recorded_run: Path) -> None:
    creds = _write(tmp_path / "c.json", f"http://127.0.0.1:{free_port()}", "0" * 40)
    result = runner.invoke(
        app, ["annotate", "push", str(recorded_run), "--credentials", str(creds), "--no-progress"]
    )
    assert result.exit_code == 1
    assert "no Label Studio answers at http://127.0.0.1:" in result.output
    assert "0" * 40 not in result.output


def test_a_wrong_token_is_refused_by_name_and_not_echoed(
    tmp_path: Path, label_studio: LabelStudioSession, recorded_run: Path
) -> None:
    wrong = "f" * 40
    creds = _write(tmp_path / "c.json", label_studio.server.url, wrong)
    out = tmp_path / "ann"
    result = runner.invoke(
        app, ["annotate", "pull", str(recorded_run), "--credentials", str(creds), "--out", str(out)]
    )
    assert result.exit_code == 1
    assert "refused the token" in result.output
    assert wrong not in result.output
    assert not out.exists()


def test_credentials_readable_by_others_are_refused(tmp_path: Path) -> None:
    path = _write(tmp_path / "c.json", "http://127.0.0.1:1", "a" * 40)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    os.chmod(path, 0o644)
    with pytest.raises(AnnotationError, match="readable by others"):
        read_credentials(path)


def test_the_environment_token_wins_and_is_hidden_from_repr(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = _write(tmp_path / "c.json", "http://127.0.0.1:1", "a" * 40)
    monkeypatch.setenv("NAMETK_LS_TOKEN", "b" * 40)
    found = resolve_credentials(url="http://example.invalid:9", credentials_file=path)
    assert found.token == "b" * 40 and found.url == "http://example.invalid:9"
    assert "b" * 40 not in repr(found)


def test_a_malformed_annotation_stops_the_pull_and_keeps_what_was_pulled(
    label_studio: LabelStudioSession,
    admin: Connection,
    annotators: list[Connection],
    multilingual_dataset: Path,
    tmp_path: Path,
) -> None:
    creds = str(label_studio.credentials_file)
    pushed = runner.invoke(
        app,
        [
            "annotate",
            "push",
            str(multilingual_dataset),
            "--credentials",
            creds,
            "--files-root",
            str(label_studio.files_root),
            "--no-progress",
        ],
    )
    assert pushed.exit_code == 0, pushed.output
    project = find_project(admin, "review", multilingual_dataset)
    assert project is not None
    tasks = {t["data"]["nametk_key"]: t for t in admin.tasks(project)}
    text = tasks["ml-0"]["data"]["text"]
    good = ReviewLabel(
        text, "front", (640, 480), "pick-and-place", "unambiguous", (LabeledSpan(0, 7, text[:7], "src"),)
    )
    good_id = annotators[0].annotate(tasks["ml-0"]["id"], review_result(good))
    out = tmp_path / "ann"
    first = runner.invoke(
        app, ["annotate", "pull", str(multilingual_dataset), "--credentials", creds, "--out", str(out)]
    )
    assert first.exit_code == 0, first.output
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    # A span whose offsets hold its text in neither unit (as a broken client or export would send).
    bad = [
        {
            "id": "s0",
            "from_name": "entities",
            "to_name": "instruction",
            "type": "labels",
            "value": {"start": 0, "end": 3, "text": "not in the text", "labels": ["src"]},
        }
    ]
    bad_id = annotators[0].annotate(tasks["ml-1"]["id"], bad)
    try:
        result = runner.invoke(
            app, ["annotate", "pull", str(multilingual_dataset), "--credentials", creds, "--out", str(out)]
        )
        assert result.exit_code == 1
        assert f"task {tasks['ml-1']['id']} (ml-1), annotation {bad_id}" in result.output
        assert "nothing pulled" in result.output
        assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    finally:
        annotators[0].update_annotation(bad_id, review_result(good_for(tasks["ml-1"]["data"]["text"])))
    assert good_id


def good_for(text: str) -> ReviewLabel:
    return ReviewLabel(text, "front", (640, 480), "pick-and-place", "unambiguous")


def test_the_token_is_in_no_file_but_its_0600_config(
    label_studio: LabelStudioSession, tmp_path: Path
) -> None:
    token = label_studio.credentials.token
    roots = [label_studio.files_root]
    holders = []
    for root in roots:
        for path in root.rglob("*"):
            if path.is_file() and path.stat().st_size < 50_000_000 and token.encode() in path.read_bytes():
                holders.append(path)
    expected = {
        label_studio.credentials_file.resolve(),
        (label_studio.data_dir / "label_studio.sqlite3").resolve(),
    }
    assert {p.resolve() for p in holders} <= expected, holders
    assert stat.S_IMODE(label_studio.credentials_file.stat().st_mode) == 0o600
    assert stat.S_IMODE(label_studio.data_dir.stat().st_mode) == 0o700  # Label Studio's database holds it too
    log = (label_studio.data_dir / "server.log").read_text(encoding="utf-8", errors="replace")
    assert token not in log and label_studio.credentials.password not in log
    assert json.loads(label_studio.credentials_file.read_text())["token"] == token
