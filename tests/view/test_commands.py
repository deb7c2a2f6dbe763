"""`nametk view`: a run into one .rrd, a clear error naming a bad file, exit codes."""

from __future__ import annotations

import shutil
from pathlib import Path

from typer.testing import CliRunner

from tests.view.conftest import read_rrd
from toolkit.cli import app

runner = CliRunner()


def test_view_saves_a_run_with_one_recording_per_trial(recorded_run: Path, tmp_path: Path) -> None:
    out = tmp_path / "run.rrd"
    result = runner.invoke(app, ["view", str(recorded_run), "--save", str(out)])
    assert result.exit_code == 0, result.output
    assert f"{recorded_run}: 2 trials" in result.output
    assert "wrote 2 recordings into" in result.output
    stores = read_rrd(out)
    assert sorted(s.name for s in stores) == sorted(
        line.split("ok", 1)[1].strip() for line in result.output.splitlines() if line.strip().startswith("ok")
    )
    assert all(" · without_naming · " in s.name for s in stores)


def test_a_bad_file_is_a_clear_error_naming_it(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + b"\0" * 64)
    out = tmp_path / "bad.rrd"
    result = runner.invoke(app, ["view", str(bad), "--save", str(out)])
    assert result.exit_code == 1
    assert f"FAIL  bad: {bad}: truncated MCAP" in result.output
    assert f"error: 1 of 1 trials failed: {bad}" in result.output


def test_a_truncated_trial_fails_and_the_others_go_through(recorded_run: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    shutil.copytree(recorded_run, run)
    victim = sorted((run / "trials").glob("*.mcap"))[-1]
    victim.write_bytes(victim.read_bytes()[:5000])
    out = tmp_path / "run.rrd"
    result = runner.invoke(app, ["view", str(run), "--save", str(out)])
    assert result.exit_code == 1
    assert f"{victim}: truncated MCAP" in result.output and "nametk logs recover" in result.output
    assert f"1 of 2 trials failed: {victim}" in result.output
    (store,) = read_rrd(out)
    assert store.name.startswith(sorted((run / "trials").glob("*.mcap"))[0].stem)


def test_one_output_at_a_time(recorded_trial: Path, tmp_path: Path) -> None:
    result = runner.invoke(app, ["view", str(recorded_trial), "--save", str(tmp_path / "x.rrd"), "--serve"])
    assert result.exit_code == 1
    assert "choose one of --save, --spawn and --serve" in result.output
    assert not (tmp_path / "x.rrd").exists()
