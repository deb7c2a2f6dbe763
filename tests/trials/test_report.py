"""`nametk report` on a real replay: the files, Table I beside the paper, the gallery from the recording."""

from __future__ import annotations

import base64
import re
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from toolkit.cli import app
from toolkit.trials.index import write_index
from toolkit.trials.pipeline import parse_pipeline
from toolkit.trials.records import TrialResult
from toolkit.trials.run import checkpoint_dirs


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory: pytest.TempPathFactory, named_right: tuple[Path, list[TrialResult]]) -> Path:
    run_dir = tmp_path_factory.mktemp("report") / "run"
    shutil.copytree(named_right[0], run_dir)
    write_index(run_dir)
    dirs = checkpoint_dirs(parse_pipeline("", source="-"))
    result = CliRunner().invoke(app, [
        "evaluate", str(run_dir), "--workers", "1", "--no-progress",
        "--imdetr", str(dirs["imdetr"]), "--matcher", str(dirs["matcher"]),
    ])
    assert result.exit_code == 0, result.output
    return run_dir / "eval"


def test_report_writes_markdown_figures_and_a_self_contained_page(evaluated: Path) -> None:
    result = CliRunner().invoke(app, ["report", str(evaluated)])
    assert result.exit_code == 0, result.output
    md = (evaluated / "report.md").read_text(encoding="utf-8")
    page = (evaluated / "report.html").read_text(encoding="utf-8")
    assert "Table I" in md and "| w/ naming | all | ours |" in md
    # The paper's with-naming SR over all instructions sits beside ours.
    assert "69.7 (209/300)" in md and "69.7 (209/300)" in page
    # Every figure the Markdown links exists; the HTML inlines them and loads nothing from outside.
    for name in re.findall(r"\]\(figures/([^)]+)\)", md):
        assert (evaluated / "figures" / name).stat().st_size > 1000
    assert not re.search(r"(src|href)=\"(https?:)?//", page)
    images = re.findall(r'src="data:image/png;base64,([^"]+)"', page)
    assert len(images) >= 3
    assert all(base64.b64decode(i)[:8] == b"\x89PNG\r\n\x1a\n" for i in images)


def test_the_provenance_names_the_scored_checkpoints_and_commit(evaluated: Path) -> None:
    import json

    CliRunner().invoke(app, ["report", "build", str(evaluated), "--out", str(evaluated / "r2")])
    md = (evaluated / "r2" / "report.md").read_text(encoding="utf-8")
    scored = json.loads((evaluated / "metrics.json").read_text(encoding="utf-8"))["scored"]
    assert scored["checkpoints"]["imdetr"][:16] in md
    assert "scored with commit" in md


def test_a_folder_that_is_not_an_evaluation_is_a_clear_error(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["report", str(tmp_path)])
    assert result.exit_code == 1
    assert "not an evaluation folder" in result.output
