"""`nametk run` on a tiny eval set: the run folder, resume, SIGKILL at random points, bad input."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from toolkit.cli import app
from toolkit.trials.index import read_index, write_index
from toolkit.trials.pipeline import parse_pipeline
from toolkit.trials.run import run_pipeline

runner = CliRunner()


@pytest.fixture(scope="session")
def tiny_eval_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from toolkit.dataset.eval_set import make_eval_set

    out = tmp_path_factory.mktemp("eval") / "eval"
    make_eval_set(out, seed=11, scenes=1, per_scene=2, progress=False)
    return out


def _pipeline_file(tmp: Path, eval_set: Path, *, extra: str = "") -> Path:
    path = tmp / "tiny.toml"
    path.write_text(
        f'[eval_set]\npath = "{eval_set}"\n[conditions]\nrun = ["without_naming"]\n'
        f"[recording]\nexecution_hz = 2.0\n[run]\nworkers = 1\n{extra}",
        encoding="utf-8",
    )
    return path


def test_a_run_indexes_its_trials_and_a_second_call_skips_them(tmp_path: Path, tiny_eval_set: Path) -> None:
    from toolkit.recording.verify import verify_run

    path = _pipeline_file(tmp_path, tiny_eval_set)
    pipeline = parse_pipeline(path.read_text(), source=str(path))
    run_dir = tmp_path / "run"
    first = run_pipeline(pipeline, run_dir, progress=False)
    assert first.planned == first.finished == 2 and first.skipped == 0
    index = read_index(run_dir)
    assert sorted(index["trial_id"]) == ["e0000-p00", "e0000-p01"]
    assert set(index["status"]) == {"finished"} and (index["bytes"] > 0).all()
    assert all(result.ok for result in verify_run(run_dir))
    from toolkit.trials.commands import summary_text

    summary = summary_text(run_dir)
    wins = int(index["success"].sum())
    assert "without_naming   manipulation  " in summary and f"({wins}/2, 95% CI" in summary
    stamps = {f.name: f.stat().st_mtime_ns for f in (run_dir / "trials").iterdir()}
    second = run_pipeline(pipeline, run_dir, progress=False)
    assert second.skipped == 2 and second.finished == 2
    assert {f.name: f.stat().st_mtime_ns for f in (run_dir / "trials").iterdir()} == stamps
    # Another pipeline may not resume this run.
    other = parse_pipeline(path.read_text() + "[naming]\nviews = 2\n", source="other.toml")
    with pytest.raises(Exception, match="holds a run of another pipeline"):
        run_pipeline(other, run_dir, progress=False)


def _nametk() -> list[str]:
    script = Path(sys.executable).with_name("nametk")
    return [str(script)] if script.exists() else [sys.executable, "-c", "from toolkit.cli import app; app()"]


def _kill_while_recording(cmd: list[str], run_dir: Path, delay_s: float) -> None:
    """Start `cmd`, wait until a trial recording has some bytes, then `delay_s`, then SIGKILL it."""
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and proc.poll() is None:
            recording = [
                f for f in (run_dir / "trials").glob("*.mcap") if not f.with_suffix(".json").exists()
            ]
            if recording and recording[0].stat().st_size > 100_000:
                break
            time.sleep(0.05)
        time.sleep(delay_s)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def test_sigkill_keeps_finished_trials_flags_the_interrupted_one_and_resume_completes(
    tmp_path: Path, tiny_eval_set: Path
) -> None:
    from toolkit.recording.reader import open_trial
    from toolkit.recording.recover import recover
    from toolkit.recording.verify import verify_trial

    path = _pipeline_file(tmp_path, tiny_eval_set)
    run_dir = tmp_path / "run"
    cmd = [*_nametk(), "run", str(path), "--out", str(run_dir), "--no-progress"]
    rng = np.random.default_rng(7)
    for delay in rng.uniform(0.0, 2.5, size=2):
        _kill_while_recording(cmd, run_dir, float(delay))
        index = write_index(run_dir)
        finished = index[index["status"] == "finished"]
        interrupted = index[index["status"] == "interrupted"]
        for file in finished["file"]:
            assert verify_trial(run_dir / file).ok, file
        if len(interrupted):
            (file,) = interrupted["file"]
            salvaged = tmp_path / f"salvaged-{delay:.2f}.mcap"
            result = recover(run_dir / file, salvaged)
            assert result.messages > 0
            log = open_trial(salvaged)
            assert (
                log.metadata["recovered"] == "true"
                and log.metadata["trial_id"] == interrupted["trial_id"].iloc[0]
            )
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    index = read_index(run_dir)
    assert sorted(index["trial_id"]) == ["e0000-p00", "e0000-p01"]  # each trial once
    assert set(index["status"]) == {"finished"}
    for file in index["file"]:
        assert verify_trial(run_dir / file).ok
    set_aside = list((run_dir / "trials" / "interrupted").glob("*.mcap"))
    assert set_aside, "the interrupted attempts' recordings are kept"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[evalset]\nseed = 1\n", r"unknown table\(s\) \[evalset\]"),
        ("[recording]\nexecution_hz = 'fast'\n", r"\[recording\] execution_hz must be float"),
        ("[recording]\nframes = 3\n", r"\[recording\]: unknown key\(s\) frames"),
        ("[naming]\nviews = 9\n", r"\[naming\]: views must be 1-4"),
        ("[conditions]\nrun = ['sometimes']\n", "run must list conditions"),
        (
            "[models]\nimdetr = 'no/such/folder'\n",
            r"\[models\] imdetr: no/such/folder is not a imdetr checkpoint",
        ),
        ("[eval_set]\npath = 'no/such/eval'\n", r"\[eval_set\] path: unknown eval set 'no/such/eval'"),
        ("[run\n", "is not valid TOML"),
    ],
)
def test_bad_pipelines_are_clear_errors_before_any_trial(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    out = tmp_path / "out"
    result = runner.invoke(app, ["run", str(path), "--out", str(out)])
    assert result.exit_code == 1
    assert "error:" in result.output and str(path) in result.output
    assert re.search(message, result.output), result.output
    assert not out.exists()


def test_a_missing_pipeline_file_is_a_clear_error(tmp_path: Path) -> None:
    result = runner.invoke(app, ["run", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "out")])
    assert result.exit_code == 1 and "cannot read pipeline file" in result.output


def test_a_training_dataset_is_not_an_eval_set(tmp_path: Path) -> None:
    from toolkit.dataset.config import DatagenConfig
    from toolkit.dataset.generate import generate_dataset
    from toolkit.executor import SerialExecutor

    data = tmp_path / "train"
    config = DatagenConfig(scenes=1, per_scene=1, views=1, width=160, height=120)
    generate_dataset(config, data, executor=SerialExecutor(), progress=False)
    path = tmp_path / "p.toml"
    path.write_text(f'[eval_set]\npath = "{data}"\n', encoding="utf-8")
    result = runner.invoke(app, ["run", str(path), "--out", str(tmp_path / "out")])
    assert result.exit_code == 1 and "not an eval set" in result.output
