"""`nametk run` and `nametk evaluate` on a real Ray cluster: the process pool's outcomes, a killed
worker's trial run again (each trial once), a bad address named with the run folder untouched."""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path
from typing import Any

import pandas as pd
import pytest
from typer.testing import CliRunner

from tests.ray_cluster import RayCluster, free_port
from toolkit.cli import app
from toolkit.executor import Backend
from toolkit.trials.index import read_index
from toolkit.trials.pipeline import parse_pipeline
from toolkit.trials.run import run_pipeline

runner = CliRunner()
# Columns that differ between any two runs (ids, times, sizes of time-stamped files, paths).
RUN_SPECIFIC = ["run_id", "wall_s", "bytes", "file"]


@pytest.fixture(scope="module")
def eval_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from toolkit.dataset.eval_set import make_eval_set

    out = tmp_path_factory.mktemp("eval") / "eval"
    make_eval_set(out, seed=11, scenes=1, per_scene=2, progress=False)
    return out


def _pipeline_text(eval_set: Path, *, conditions: str = '"without_naming", "with_naming"') -> str:
    return (
        f'[eval_set]\npath = "{eval_set}"\n[conditions]\nrun = [{conditions}]\n'
        "[recording]\nexecution_hz = 2.0\n[run]\nworkers = 2\n"
    )


def _timeless(value: Any) -> Any:
    """`value` without its durations (`wall_s`, `cpu_s`: how long, not what happened)."""
    if isinstance(value, dict):
        return {k: _timeless(v) for k, v in value.items() if k not in ("wall_s", "cpu_s")}
    if isinstance(value, list):
        return [_timeless(v) for v in value]
    return value


def _outcomes(run_dir: Path) -> tuple[pd.DataFrame, dict[str, Any]]:
    from toolkit.recording.reader import open_trial

    index = read_index(run_dir).sort_values("trial_id").reset_index(drop=True)
    recorded = {
        row.trial_id: _timeless(open_trial(run_dir / row.file).json_messages("/trial/outcome"))
        for row in index.itertuples()
    }
    return index.drop(columns=RUN_SPECIFIC), recorded


@pytest.mark.slow
def test_a_small_run_and_its_replay_on_ray_match_the_process_pool(
    ray_cluster: RayCluster, eval_set: Path, tmp_path: Path
) -> None:
    from toolkit.evaluate.commands import _run_checkpoints
    from toolkit.evaluate.evaluate import evaluate_run
    from toolkit.evaluate.replay import ReplayConfig

    pipeline = parse_pipeline(_pipeline_text(eval_set), source="tiny.toml")
    on_pool = run_pipeline(pipeline, tmp_path / "pool", progress=False)
    on_ray = run_pipeline(
        pipeline, tmp_path / "ray", backend=Backend("ray", ray_cluster.address), progress=False
    )
    assert on_pool.planned == on_ray.planned == on_ray.finished and on_ray.planned >= 4
    pool_index, pool_outcomes = _outcomes(tmp_path / "pool")
    ray_index, ray_outcomes = _outcomes(tmp_path / "ray")
    pd.testing.assert_frame_equal(ray_index, pool_index)
    assert ray_outcomes == pool_outcomes
    dirs = _run_checkpoints(tmp_path / "pool")
    config = ReplayConfig(imdetr_dir=dirs["imdetr"], matcher_dir=dirs["matcher"])
    tables = {}
    for name, backend in (("pool", Backend()), ("ray", Backend("ray", ray_cluster.address))):
        table, _ = evaluate_run(
            tmp_path / name, tmp_path / f"eval-{name}", config, backend=backend, progress=False
        )
        tables[name] = table.drop(columns=["file"])
    pd.testing.assert_frame_equal(tables["ray"], tables["pool"])
    # nametk evaluate with an address where no cluster listens: named, and no evaluation folder made.
    address = f"127.0.0.1:{free_port()}"
    target = tmp_path / "eval-bad"
    args = ["evaluate", str(tmp_path / "pool"), "--out", str(target), "--executor", "ray"]
    result = runner.invoke(app, [*args, "--ray-address", address])
    assert result.exit_code == 1 and f"cannot reach a Ray cluster at {address}" in result.output
    assert not target.exists()


@pytest.mark.slow
def test_a_ray_worker_killed_mid_trial_is_replaced_and_its_trial_run_again(
    ray_cluster: RayCluster, eval_set: Path, tmp_path: Path
) -> None:
    pipeline = parse_pipeline(_pipeline_text(eval_set, conditions='"without_naming"'), source="t.toml")
    run_dir = tmp_path / "run"
    killed: list[int] = []

    def kill_while_recording() -> None:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline:
            recording = [
                f for f in (run_dir / "trials").glob("*.mcap") if not f.with_suffix(".json").exists()
            ]
            workers = ray_cluster.worker_pids()
            if recording and recording[0].stat().st_size > 50_000 and len(workers) == 1:
                os.kill(workers[0], signal.SIGKILL)
                killed.append(workers[0])
                return
            time.sleep(0.05)

    killer = threading.Thread(target=kill_while_recording, daemon=True)
    killer.start()
    summary = run_pipeline(
        pipeline, run_dir, workers=1, backend=Backend("ray", ray_cluster.address), progress=False
    )
    killer.join()
    assert killed, "a worker was killed while it recorded a trial"
    index = read_index(run_dir)
    assert summary.finished == summary.planned == len(index) == 2
    assert sorted(index["trial_id"]) == ["e0000-p00", "e0000-p01"]  # each trial once
    assert set(index["status"]) == {"finished"}
    assert list((run_dir / "trials" / "interrupted").glob("*.mcap")), "the killed attempt is set aside"


def test_a_bad_ray_address_for_nametk_run_is_named_and_the_run_folder_untouched(
    eval_set: Path, tmp_path: Path
) -> None:
    path = tmp_path / "tiny.toml"
    path.write_text(_pipeline_text(eval_set), encoding="utf-8")
    out = tmp_path / "run"
    out.mkdir()
    (out / "notes.txt").write_text("mine", encoding="utf-8")
    before = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*")}
    address = f"127.0.0.1:{free_port()}"
    result = runner.invoke(
        app, ["run", str(path), "--out", str(out), "--executor", "ray", "--ray-address", address]
    )
    assert result.exit_code == 1, result.output
    assert f"cannot reach a Ray cluster at {address}" in result.output
    assert {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*")} == before
    # The same choice from the pipeline file's [run] table.
    path.write_text(
        _pipeline_text(eval_set) + f'executor = "ray"\nray_address = "{address}"\n', encoding="utf-8"
    )
    result = runner.invoke(app, ["run", str(path), "--out", str(out)])
    assert result.exit_code == 1 and f"cannot reach a Ray cluster at {address}" in result.output
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('[run]\nexecutor = "dask"\n', r"t.toml \[run\]: executor must be one of process, ray, got 'dask'"),
        ('[run]\nray_address = "h:1"\n', r"t.toml \[run\]: a Ray address \(h:1\) needs executor ray"),
    ],
)
def test_bad_run_tables_are_config_errors(text: str, message: str) -> None:
    from toolkit.errors import ConfigError

    with pytest.raises(ConfigError, match=message):
        parse_pipeline(text, source="t.toml")
    assert parse_pipeline('[run]\nexecutor = "ray"\n', source="t.toml").run.backend == Backend("ray")
