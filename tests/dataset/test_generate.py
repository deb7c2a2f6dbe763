"""Generation: deterministic by seed whatever the workers, resumable after SIGKILL, bad input refused."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.dataset.conftest import TINY, digest
from toolkit.dataset.config import DatagenConfig, load_datagen_config
from toolkit.dataset.generate import generate_dataset
from toolkit.dataset.language_step import generator_config
from toolkit.dataset.layout import MANIFEST
from toolkit.errors import ConfigError, DatasetError
from toolkit.executor import ProcessExecutor, SerialExecutor
from toolkit.language.generator import GeneratorConfig

REPO = Path(__file__).resolve().parents[2]


def test_the_reference_dataset_has_what_was_asked(reference_dataset: Path) -> None:
    manifest = json.loads((reference_dataset / MANIFEST).read_text())
    assert manifest["complete"] and manifest["format_version"] == 1 and manifest["seed"] == TINY.seed
    assert manifest["counts"]["scenes"] == 4
    assert manifest["counts"]["instructions"] == 16
    assert manifest["completed_scene_ids"] == ["s000000", "s000001", "s000002", "s000003"]
    assert [s["name"] for s in manifest["shards"]] == [f"shard-0000{k}" for k in range(4)]
    assert sorted(p.name for p in (reference_dataset / "shards/shard-00002/scenes/s000002").iterdir()) == [
        "back.depth.png",
        "back.json",
        "back.mask.png",
        "back.rgb.png",
        "front.depth.png",
        "front.json",
        "front.mask.png",
        "front.rgb.png",
        "scene.json",
    ]


def test_same_seed_same_dataset_with_two_worker_processes(reference_dataset: Path, tmp_path: Path) -> None:
    with ProcessExecutor(2) as executor:
        generate_dataset(TINY, tmp_path / "again", executor=executor, progress=False)
    assert digest(tmp_path / "again") == digest(reference_dataset)


def test_another_seed_gives_another_dataset(reference_dataset: Path, tmp_path: Path) -> None:
    other = TINY.replace(seed=4, scenes=1)
    with SerialExecutor() as executor:
        generate_dataset(other, tmp_path / "other", executor=executor, progress=False)
    ours = digest(tmp_path / "other")["shards/shard-00000/instructions.parquet"]
    theirs = digest(reference_dataset)["shards/shard-00000/instructions.parquet"]
    assert ours != theirs


_RUN = """
import sys
from pathlib import Path
import toolkit.sim
from tests.dataset.conftest import TINY
from toolkit.dataset.generate import generate_dataset
from toolkit.executor import SerialExecutor
with SerialExecutor() as ex:
    generate_dataset(TINY, Path(sys.argv[1]), executor=ex, progress=False)
"""


def test_a_killed_run_resumes_to_the_same_dataset(reference_dataset: Path, tmp_path: Path) -> None:
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, "-c", _RUN, str(out)],
        cwd=REPO,
        start_new_session=True,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    done: list[str] = []
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            done = json.loads((out / MANIFEST).read_text())["completed_scene_ids"]
        except (FileNotFoundError, json.JSONDecodeError, KeyError):
            done = []
        if done:
            break
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert 1 <= len(done) < TINY.scenes, f"the run was not caught mid-way (completed {done})"
    killed = json.loads((out / MANIFEST).read_text())
    assert not killed["complete"]
    with SerialExecutor() as executor:
        generate_dataset(TINY, out, executor=executor, progress=False)
    assert digest(out) == digest(reference_dataset)


def test_a_directory_with_another_dataset_is_refused(reference_dataset: Path) -> None:
    before = (reference_dataset / MANIFEST).read_text()
    with SerialExecutor() as executor, pytest.raises(DatasetError, match=r"different dataset.*per_scene"):
        generate_dataset(TINY.replace(per_scene=5), reference_dataset, executor=executor, progress=False)
    assert (reference_dataset / MANIFEST).read_text() == before


def test_a_non_empty_directory_without_manifest_is_refused(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("mine")
    with SerialExecutor() as executor, pytest.raises(DatasetError, match="not empty"):
        generate_dataset(TINY, tmp_path, executor=executor, progress=False)


def test_bad_configs_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="scenes must be at least 1, got -3"):
        DatagenConfig(scenes=-3)
    with pytest.raises(ConfigError, match="views must be at most 4"):
        DatagenConfig(views=5)
    bad_toml = tmp_path / "bad.toml"
    bad_toml.write_text("scenes = [1,\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_datagen_config(bad_toml)
    unknown = tmp_path / "unknown.toml"
    unknown.write_text("scenes = 3\nscene_count = 4\n")
    with pytest.raises(ConfigError, match=r"unknown key.*scene_count"):
        load_datagen_config(unknown)
    wrong_type = tmp_path / "type.toml"
    wrong_type.write_text('scenes = "many"\n')
    with pytest.raises(ConfigError, match="scenes must be int"):
        load_datagen_config(wrong_type)
    generator = tmp_path / "gen.toml"
    generator.write_text('[generator]\nsplit = "test"\n')
    config = load_datagen_config(generator)
    with SerialExecutor() as executor, pytest.raises(ConfigError, match="split"):
        generate_dataset(config, tmp_path / "g", executor=executor, progress=False)
    assert not (tmp_path / "g").exists()


def test_the_paper_scale_config_loads() -> None:
    config = load_datagen_config(REPO / "pipelines" / "datagen.toml")
    assert (config.scenes, config.per_scene, config.views) == (10_000, 25, 4)
    assert (config.min_objects, config.max_objects) == (1, 10)
    assert config.scenes * config.per_scene == 250_000


def test_the_relations_training_set_is_the_cpu_recipe_with_more_relations() -> None:
    config = load_datagen_config(REPO / "pipelines" / "imdetr_train_relations.toml")
    assert (config.scenes, config.per_scene, config.views, config.seed) == (800, 25, 4, 0)
    assert generator_config(config.generator).spatial_rate == 0.25
    assert GeneratorConfig().spatial_rate == 0.1
