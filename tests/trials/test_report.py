"""`nametk report` on a real replay: the files, Table I beside the paper, the gallery from the recording."""

from __future__ import annotations

import base64
import json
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


def test_the_failure_gallery_draws_a_failed_trial_from_its_recording(evaluated: Path, tmp_path: Path) -> None:
    import cv2
    import numpy as np
    import pandas as pd

    from toolkit.report.figures import GT_COLOUR

    failed = tmp_path / "eval"
    shutil.copytree(evaluated, failed)
    table = pd.read_parquet(failed / "trials.parquet")
    row = table.index[table["kind"] == "manipulation"][0]
    # As a trial that found no phrases would read: failed, nothing chosen, only the truth to draw.
    table.loc[row, ["success", "reason", "boxes"]] = [False, "wrong phrases", "{}"]
    table.to_parquet(failed / "trials.parquet", index=False)
    result = CliRunner().invoke(app, ["report", str(failed)])
    assert result.exit_code == 0, result.output
    trial_id = table.loc[row, "trial_id"]
    picture = cv2.imread(str(failed / "figures" / f"failure_{trial_id}.png"))[..., ::-1]
    assert picture.shape[:2] == (480, 640)
    # The true src box is drawn in green along its edge.
    x0, y0, x1, _ = (round(v) for v in json.loads(table.loc[row, "gt_boxes"])["src"])
    edge = picture[y0, x0:x1].astype(int)
    assert (np.abs(edge - np.array(GT_COLOUR)).sum(axis=1) < 30).mean() > 0.5
    md = (failed / "report.md").read_text(encoding="utf-8")
    assert "Failure gallery" in md and f"{trial_id} (with_naming, manipulation): wrong phrases" in md
