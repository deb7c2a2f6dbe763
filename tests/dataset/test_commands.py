"""The `nametk data` command functions, through typer's CliRunner."""

from __future__ import annotations

import json
from pathlib import Path

import typer
from typer.testing import CliRunner

from toolkit.dataset import commands
from toolkit.errors import NametkError


def _app() -> typer.Typer:
    app = typer.Typer()
    app.command("generate")(commands.generate)
    app.command("eval-set")(commands.eval_set)
    app.command("import")(commands.import_)
    return app


def test_generate_reads_a_config_and_options_override_it(tmp_path: Path) -> None:
    config = tmp_path / "small.toml"
    config.write_text(
        "scenes = 5\nper_scene = 2\nviews = 1\nwidth = 96\nheight = 72\n[generator]\nsplit = 'all'\n"
    )
    out = tmp_path / "data"
    result = CliRunner().invoke(
        _app(),
        [
            "generate",
            "--config",
            str(config),
            "--scenes",
            "1",
            "--out",
            str(out),
            "--workers",
            "1",
            "--no-progress",
            "--seed",
            "2",
        ],
    )
    assert result.exit_code == 0, result.output
    assert "1 scenes, 2 instructions" in result.output
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["config"]["scenes"] == 1 and manifest["config"]["width"] == 96
    assert manifest["config"]["generator"] == {"split": "all"} and manifest["seed"] == 2


def test_generate_refuses_a_negative_scene_count(tmp_path: Path) -> None:
    result = CliRunner().invoke(
        _app(), ["generate", "--scenes", "-1", "--out", str(tmp_path / "d"), "--workers", "1"]
    )
    assert isinstance(result.exception, NametkError)
    assert "scenes must be at least 1, got -1" in str(result.exception)
    assert not (tmp_path / "d").exists()
