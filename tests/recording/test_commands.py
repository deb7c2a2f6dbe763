"""`nametk logs info | verify | recover`, and the info library behind them."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from tests.recording.conftest import Written, write_trial
from toolkit.cli import app
from toolkit.recording.info import run_info, trial_info

runner = CliRunner()


@pytest.mark.parametrize("command", ["info", "verify", "recover"])
def test_help_shows_an_example(command: str) -> None:
    result = runner.invoke(app, ["logs", command, "--help"])
    assert result.exit_code == 0, result.output
    assert "Example:" in result.output and f"nametk logs {command}" in result.output


def test_info_prints_topics_and_outcome(trial: Written) -> None:
    result = runner.invoke(app, ["logs", "info", str(trial.path)])
    assert result.exit_code == 0, result.output
    for topic in ("/camera/front/rgb", "/robot/joint_states", "/tf", "/execution/front/image"):
        assert topic in result.output
    assert "100.0 Hz" in result.output
    assert "success=True" in result.output and "'placed'" in result.output
    assert "manipulation / with_naming" in result.output


def test_trial_info(trial: Written) -> None:
    info = trial_info(trial.path)
    assert info.outcome == {"success": True, "reason": "placed", "executed": True}
    assert info.duration_s == pytest.approx(0.29, abs=0.01)
    assert not info.recovered
    assert {t.topic for t in info.topics} >= {"/camera/front/rgb", "/trial/outcome"}


def test_verify_exits_0_on_a_good_file_and_1_on_a_bad_one(trial: Written, tmp_path: Path) -> None:
    good = runner.invoke(app, ["logs", "verify", str(trial.path)])
    assert good.exit_code == 0, good.output
    assert "1 passed, 0 failed" in good.output
    bad_path = write_trial(tmp_path / "bad.mcap", steps=2, views=("front",), outcome=False).path
    bad = runner.invoke(app, ["logs", "verify", str(bad_path)])
    assert bad.exit_code == 1
    assert "FAIL" in bad.output and "no /trial/outcome" in bad.output
    assert "error: 1 of 1 failed verification" in bad.output


def test_recover_writes_a_file_that_verify_opens(trial: Written, tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(trial.path.read_bytes()[:-64])
    assert runner.invoke(app, ["logs", "verify", str(cut)]).exit_code == 1
    out = tmp_path / "fixed.mcap"
    result = runner.invoke(app, ["logs", "recover", str(cut), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "metadata kept" in result.output and "pipeline.toml" in result.output
    assert runner.invoke(app, ["logs", "verify", str(out)]).exit_code == 0
    again = runner.invoke(app, ["logs", "recover", str(cut), "--out", str(out)])
    assert again.exit_code == 1 and "already exists" in again.output
    info = runner.invoke(app, ["logs", "info", str(out)])
    assert "RECOVERED from cut.mcap" in info.output


def test_run_info_counts_and_rates(tmp_path: Path) -> None:
    run = tmp_path / "run"
    (run / "trials").mkdir(parents=True)
    rows = []
    for i, (condition, success) in enumerate(
        [("with_naming", True), ("with_naming", False), ("without_naming", True)]
    ):
        write_trial(run / "trials" / f"t{i}.mcap", steps=1, views=("front",))
        rows.append(
            {
                "file": f"trials/t{i}.mcap",
                "status": "finished",
                "kind": "manipulation",
                "condition": condition,
                "success": success,
            }
        )
    rows.append(
        {
            "file": "trials/t9.mcap",
            "status": "crashed",
            "kind": "manipulation",
            "condition": "with_naming",
            "success": None,
        }
    )
    pd.DataFrame(rows).to_parquet(run / "trials.parquet")
    info = run_info(run)
    assert info.trials == 4 and info.indexed
    assert info.counts[("manipulation", "with_naming", "finished")] == 2
    assert info.counts[("manipulation", "with_naming", "crashed")] == 1
    rate = info.success[("manipulation", "with_naming")]
    assert (rate.k, rate.n) == (1, 2)
    assert info.total_bytes == sum(f.stat().st_size for f in (run / "trials").glob("*.mcap"))
    result = runner.invoke(app, ["logs", "info", str(run)])
    assert result.exit_code == 0, result.output
    assert "crashed" in result.output and "success manipulation / with_naming:  50.0% (1/2" in result.output
    verify = runner.invoke(app, ["logs", "verify", str(run)])
    assert verify.exit_code == 0 and "4 passed, 0 failed" in verify.output  # a crashed row needs no file


def test_run_info_without_an_index_lists_files(tmp_path: Path) -> None:
    write_trial(tmp_path / "trials" / "a.mcap", steps=1, views=("front",))
    info = run_info(tmp_path)
    assert not info.indexed and [f.name for f in info.files] == ["a.mcap"]
    result = runner.invoke(app, ["logs", "info", str(tmp_path)])
    assert "a.mcap" in result.output


def test_info_on_a_truncated_file_exits_1_with_a_message(trial: Written, tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(trial.path.read_bytes()[:1000])
    result = runner.invoke(app, ["logs", "info", str(cut)])
    assert result.exit_code == 1
    assert "truncated MCAP" in result.output and "nametk logs recover" in result.output
