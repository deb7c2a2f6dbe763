"""Datasets made on a real Ray cluster: byte for byte the process pool's, also when a worker is
killed mid-task or the scenes travel through a worker-output URL; a bad address changes nothing."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

from tests.dataset.conftest import TINY
from tests.ray_cluster import RayCluster, free_port
from toolkit.cli import app
from toolkit.dataset.generate import generate_dataset
from toolkit.dataset.layout import MANIFEST
from toolkit.dataset.staging import StagingExecutor
from toolkit.executor import SerialExecutor
from toolkit.ray_executor import RayExecutor

runner = CliRunner()


def file_hashes(root: Path) -> dict[str, str]:
    """Every file under `root` by SHA-256: byte for byte, tables included."""
    return {
        p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def _kill_when_scenes_appear(root: Path, pid: int, killed: threading.Event) -> None:
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline:
        if any((root / "shards").glob("*/scenes/*/scene.json")):
            os.kill(pid, signal.SIGKILL)
            killed.set()
            return
        time.sleep(0.05)


def test_a_killed_ray_worker_s_scenes_are_redone_and_the_dataset_is_the_same(
    ray_cluster: RayCluster, reference_dataset: Path, tmp_path: Path
) -> None:
    out = tmp_path / "data"
    killed = threading.Event()
    with RayExecutor(2, address=ray_cluster.address) as executor:
        victim = executor.worker_pids()[0]
        killer = threading.Thread(target=_kill_when_scenes_appear, args=(out, victim, killed))
        killer.start()
        manifest = generate_dataset(TINY, out, executor=executor, progress=False)
        killer.join()
        assert killed.is_set() and victim not in executor.worker_pids()
    # The first scene was written while both workers still held tasks: the victim died mid-task.
    assert manifest.counts["scenes"] == 4 and len(manifest.completed_scene_ids) == 4
    assert file_hashes(out) == file_hashes(reference_dataset)


def test_scenes_staged_through_a_worker_output_url_land_in_the_dataset(
    ray_cluster: RayCluster, reference_dataset: Path, tmp_path: Path
) -> None:
    out, exchange = tmp_path / "data", tmp_path / "exchange"
    cmd = [
        str(Path(sys.executable).with_name("nametk")), "data", "generate", "--out", str(out),
        "--scenes", "4", "--per-scene", "4", "--seed", "3", "--views", "2", "--workers", "2",
        "--executor", "ray", "--ray-address", ray_cluster.address,
        "--worker-output", exchange.as_uri(), "--no-progress",
    ]  # fmt: skip
    config = tmp_path / "tiny.toml"
    config.write_text("width = 160\nheight = 120\nscenes_per_shard = 1\n", encoding="utf-8")
    done = subprocess.run(
        [*cmd, "--config", str(config)],
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, **ray_cluster.env},
    )
    assert done.returncode == 0, done.stderr
    assert "4 scenes, 16 instructions in 4 shards" in done.stdout
    assert file_hashes(out) == file_hashes(reference_dataset)
    assert not [p for p in exchange.rglob("*") if p.is_file()], "staged copies are removed once fetched"


def test_staging_works_with_any_executor(reference_dataset: Path, tmp_path: Path) -> None:
    out = tmp_path / "data"
    with StagingExecutor(SerialExecutor(), (tmp_path / "exchange").as_uri()) as executor:
        generate_dataset(TINY, out, executor=executor, progress=False)
    assert file_hashes(out) == file_hashes(reference_dataset)


def test_an_eval_set_staged_through_a_worker_output_is_the_one_made_in_place(tmp_path: Path) -> None:
    from toolkit.dataset.eval_set import make_eval_set

    make_eval_set(tmp_path / "direct", seed=5, scenes=1, per_scene=2, progress=False)
    with StagingExecutor(SerialExecutor(), (tmp_path / "exchange").as_uri()) as executor:
        make_eval_set(tmp_path / "staged", seed=5, scenes=1, per_scene=2, executor=executor, progress=False)
    assert file_hashes(tmp_path / "staged") == file_hashes(tmp_path / "direct")


@pytest.mark.parametrize("existing", [False, True], ids=["new-folder", "resumed-folder"])
def test_a_bad_ray_address_is_named_and_the_output_is_untouched(tmp_path: Path, existing: bool) -> None:
    out = tmp_path / "data"
    if existing:
        out.mkdir()
        (out / "keep.txt").write_text("mine", encoding="utf-8")
    before = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*")}
    address = f"127.0.0.1:{free_port()}"
    for command in (["data", "generate", "--scenes", "1"], ["data", "eval-set", "--scenes", "1"]):
        result = runner.invoke(
            app, [*command, "--out", str(out), "--executor", "ray", "--ray-address", address]
        )
        assert result.exit_code == 1, result.output
        assert f"cannot reach a Ray cluster at {address}" in result.output
    assert {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*")} == before


def test_a_ray_address_without_the_ray_executor_is_refused(tmp_path: Path) -> None:
    result = runner.invoke(app, ["data", "generate", "--out", str(tmp_path / "d"), "--ray-address", "h:1"])
    assert result.exit_code == 1 and "--ray-address h:1 needs --executor ray" in result.output
    assert not (tmp_path / "d").exists()


def test_a_datagen_file_s_run_table_chooses_the_executor(tmp_path: Path) -> None:
    from toolkit.dataset.config import load_datagen_file
    from toolkit.errors import ConfigError
    from toolkit.executor import Backend

    path = tmp_path / "d.toml"
    path.write_text(
        'scenes = 3\n[run]\nexecutor = "ray"\nray_address = "10.0.0.5:6379"\nworker_output = "s3://b/x"\n',
        encoding="utf-8",
    )
    config, run = load_datagen_file(path)
    assert config.scenes == 3 and run.backend == Backend("ray", "10.0.0.5:6379")
    assert run.worker_output == "s3://b/x" and run.workers == 0
    path.write_text('[run]\nexecutor = "dask"\n', encoding="utf-8")
    with pytest.raises(ConfigError, match=r"d.toml \[run\]: executor must be one of process, ray"):
        load_datagen_file(path)
    path.write_text("[run]\nthreads = 3\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"\[run\]: unknown key\(s\) threads"):
        load_datagen_file(path)


@pytest.mark.slow
def test_a_killed_ray_driver_takes_its_workers_along_and_the_resume_completes_the_dataset(
    ray_cluster: RayCluster, reference_dataset: Path, tmp_path: Path
) -> None:
    out = tmp_path / "data"
    config = tmp_path / "tiny.toml"
    config.write_text(
        "scenes = 4\nper_scene = 4\nseed = 3\nviews = 2\nwidth = 160\nheight = 120\nscenes_per_shard = 1\n"
        f'[run]\nworkers = 2\nexecutor = "ray"\nray_address = "{ray_cluster.address}"\n',
        encoding="utf-8",
    )
    cmd = [str(Path(sys.executable).with_name("nametk")), "data", "generate", "--config", str(config)]
    cmd += ["--out", str(out), "--no-progress"]
    env = {**os.environ, **ray_cluster.env}
    driver = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 300
        while not any((out / "shards").glob("*/scenes/*/scene.json")) and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        driver.kill()
        driver.wait()
    deadline = time.monotonic() + 60
    while ray_cluster.worker_pids() and time.monotonic() < deadline:
        time.sleep(0.5)
    assert not ray_cluster.worker_pids(), "the killed driver's workers were ended by Ray"
    assert json.loads((out / MANIFEST).read_text(encoding="utf-8"))["complete"] is False
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert file_hashes(out) == file_hashes(reference_dataset)
