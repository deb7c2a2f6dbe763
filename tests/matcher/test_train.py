"""A tiny real training run: crops rendered from sim scenes, ArcFace steps, checkpoint, resume, CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from toolkit.errors import ConfigError
from toolkit.matcher.checkpoint import CONFIG_FILE, WEIGHTS_FILE, load_embedder
from toolkit.matcher.commands import matcher as matcher_command
from toolkit.matcher.dataset import CropDataConfig, decode, generate_crops
from toolkit.matcher.train import MatcherTrainConfig, train_matcher
from toolkit.sim.appearance import AppearanceEditor, variant_transform
from toolkit.sim.catalog import Catalog
from toolkit.sim.scene import rebuild, sample_scene

TINY = CropDataConfig(n_scenes=2, rounds=1, variants=3, object_range=(3, 4), workers=1)


def test_variants_recolour_the_compiled_model_and_reset_restores_it(catalog: Catalog) -> None:
    world = rebuild(sample_scene(5, catalog, n_objects=2), catalog)
    before = world.model.geom_rgba.copy()
    editor = AppearanceEditor(world)
    inst = world.instances[0]
    editor.recolour(0, inst.catalog_id, 2, rng=np.random.default_rng(0))
    changed = np.flatnonzero(np.any(world.model.geom_rgba != before, axis=1))
    assert len(changed) > 0 and set(world.model.geom_bodyid[changed]) == {inst.body_id}
    editor.reset()
    np.testing.assert_array_equal(world.model.geom_rgba, before)
    assert variant_transform("apple", 1) == variant_transform("apple", 1) != variant_transform("apple", 2)


def test_a_near_variant_changes_a_colour_less_than_a_far_one() -> None:
    red = np.array([0.8, 0.1, 0.1])
    far = [np.abs(variant_transform("apple", v).apply(red) - red).max() for v in range(1, 6)]
    near = [np.abs(variant_transform("apple", v, near=True).apply(red) - red).max() for v in range(5)]
    assert variant_transform("apple", 0, near=True) != variant_transform("apple", 0)
    assert 0.0 < max(near) < min(far) and len(set(near)) == 5


def test_crops_are_labelled_and_deterministic() -> None:
    a, b = generate_crops(TINY, seed=3), generate_crops(TINY, seed=3)
    assert len(a) > 5 and a.inputs.shape[1:] == (5, 64, 64)
    np.testing.assert_array_equal(a.inputs, b.inputs)
    np.testing.assert_array_equal(a.labels, b.labels)
    x = decode(a.inputs)
    assert x.min() >= -1 and x.max() <= 1
    assert set(np.unique(x[:, 4])) <= {0.0, 1.0}  # the mask channel


def test_train_resume_and_load(tmp_path: Path) -> None:
    config = MatcherTrainConfig(data=TINY, steps=4, batch_size=8, save_every=2, threads=1, precision="fp32")
    result = train_matcher(config, tmp_path, seed=1, progress=False)
    assert (tmp_path / WEIGHTS_FILE).exists() and (tmp_path / "state.safetensors").exists()
    meta = json.loads((tmp_path / CONFIG_FILE).read_text())["meta"]
    assert meta["seed"] == 1 and meta["n_crops"] == result.n_crops
    # The state of step 2 (of 4) is on disk: resuming continues from it and reuses the cached crops.
    resumed = train_matcher(config, tmp_path, seed=1, progress=False, resume=True)
    assert resumed.resumed_from == 2
    assert resumed.data_wall_s < result.data_wall_s
    longer = MatcherTrainConfig(data=TINY, steps=6, batch_size=8, save_every=2, threads=1, precision="fp32")
    with pytest.raises(ConfigError, match="same step count"):
        train_matcher(longer, tmp_path, seed=1, progress=False, resume=True)
    embedder = load_embedder(tmp_path)
    from toolkit.perception.crops import ObjectCrop

    mask = np.ones((30, 30), dtype=bool)
    crop = ObjectCrop(rgb=np.full((30, 30, 3), 200, np.uint8), depth_m=np.full((30, 30), 0.9, np.float32),
                      mask=mask, box_xyxy=(0, 0, 30, 30), size_m=(0.05, 0.05))
    emb = embedder.embed([crop, crop])
    np.testing.assert_allclose(np.linalg.norm(emb, axis=1), 1.0, rtol=1e-5)


def test_the_cli_command_trains_a_checkpoint(tmp_path: Path) -> None:
    app = typer.Typer()
    app.command()(matcher_command)
    out = tmp_path / "run"
    result = CliRunner().invoke(app, ["--out", str(out), "--scenes", "2", "--variants", "2", "--steps", "2",
                                      "--batch-size", "8", "--workers", "1", "--precision", "fp32",
                                      "--no-progress"])
    assert result.exit_code == 0, result.output
    assert "matcher checkpoint in" in result.output
    assert (out / WEIGHTS_FILE).exists()
