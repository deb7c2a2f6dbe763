"""Importing bags written from rendered sim scenes made to look like a RealSense recording."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tests.ros2.conftest import NAMING_TEXT, PLACE_TEXT, make_bag, mapping_text, write_mapping
from toolkit.errors import BagError
from toolkit.recording import open_trial
from toolkit.recording.verify import verify_run
from toolkit.ros2.bag import bag_sha256
from toolkit.ros2.importer import import_bags
from toolkit.ros2.mapping import load_mapping
from toolkit.ros2.sim_bag import ALIGNED_DEPTH_INFO_TOPIC, COLOR_INFO_TOPIC, NS_PER_S


def _left_behind(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if p.name.startswith(".run") or p.name == "run")


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_bag_becomes_verified_trials_with_its_identity_and_no_truth(tmp_path, default_bags, storage):
    bag = default_bags[storage]
    mapping = load_mapping(write_mapping(tmp_path, mapping_text()))
    summary = import_bags([bag.path], mapping, tmp_path / "run")

    assert summary.trials == 2
    assert all(r.ok for r in verify_run(tmp_path / "run")), [r.problems for r in verify_run(tmp_path / "run")]
    index = pd.read_parquet(tmp_path / "run" / "trials.parquet")
    assert list(index["kind"]) == ["naming", "manipulation"]
    assert list(index["text"]) == [NAMING_TEXT, PLACE_TEXT]
    assert index["success"].isna().all() and set(index["status"]) == {"finished"}
    assert index["table_scene_id"].nunique() == 1  # the naming and the pick-and-place share an episode
    digest = bag_sha256(bag.path)
    for row in index.itertuples():
        trial = open_trial(tmp_path / "run" / str(row.file))
        assert trial.metadata["bag_sha256"] == digest
        assert trial.metadata["bag_path"] == str(bag.path.resolve())
        assert trial.metadata["bag_storage"] == storage
        assert trial.metadata["origin"] == "ros2_bag" and trial.metadata["gt_source"] == "none"
        topics = set(trial.topic_counts())
        assert "/ground_truth" not in topics and "/imdetr/prediction" not in topics
        assert trial.json_messages("/trial/outcome")[0]["success"] is None
        assert abs(float(trial.metadata["pair_error_ms"])) <= 20.0
    run = json.loads((tmp_path / "run" / "run.json").read_text())
    assert run["bags"][0]["sha256"] == digest and run["origin"] == "ros2_bag"


def test_the_observation_is_the_camera_image_nearest_the_instruction(tmp_path, default_bags):
    bag = default_bags["mcap"]
    mapping = load_mapping(write_mapping(tmp_path, mapping_text()))
    import_bags([bag.path], mapping, tmp_path / "run")
    naming = open_trial(tmp_path / "run" / "trials" / "bag-t000.mcap")
    obs = naming.observations()["front"]
    # the colour frame nearest the instruction that has a depth frame within 20 ms (depth runs at half
    # the colour rate, so that is the nearest or the next one)
    assert abs(obs.time_ns - bag.instruction_ns[0]) <= 2 * NS_PER_S // 30 + 5_000_000
    assert abs(float(naming.metadata["pair_error_ms"])) <= 20.0
    assert obs.rgb.shape == (480, 640, 3) and obs.depth_m.shape == (480, 640)
    # bgr8 came back as RGB: the rendered scene, up to the camera's sensor noise
    clean = bag.clean_depth_m[0]
    valid = (obs.depth_m > 0) & (clean > 0)
    assert np.median(np.abs(obs.depth_m[valid] - clean[valid])) < 0.003  # RealSense-like noise at ~0.8 m
    assert 0.6 < valid.sum() / (clean > 0).sum() < 1.0  # holes stay holes (0 = no reading)
    assert np.array_equal(obs.depth_m, np.round(obs.depth_m * 1000) / 1000)  # whole millimetres
    pose = obs.world_from_camera
    assert pose[2, 3] > 0.3  # the camera's mount from /tf_static: above the table
    joints = naming.json_messages("/robot/joint_states")
    assert len(joints) >= 40 and naming.json_messages("/trial/outcome")[0]["executed"] is True


def test_rgb_matches_the_rendered_colour(tmp_path, scenes):
    from toolkit.sim.catalog import default_catalog
    from toolkit.sim.render import SceneRenderer
    from toolkit.sim.scene import rebuild

    bag = make_bag(tmp_path, scenes, color_encoding="rgb8", depth_encoding="32FC1")
    mapping = load_mapping(write_mapping(tmp_path, mapping_text()))
    import_bags([bag.path], mapping, tmp_path / "run")
    obs = open_trial(tmp_path / "run" / "trials" / "bag-t001.mcap").observations()["front"]
    with SceneRenderer(rebuild(scenes[1], default_catalog()), amodal=False) as renderer:
        rendered = renderer.render_rgb("front")
    assert np.abs(obs.rgb.astype(int) - rendered.astype(int)).mean() < 3.0


def test_a_separate_depth_camera_is_registered_to_colour(tmp_path, scenes):
    bag = make_bag(tmp_path, scenes, depth_size=(320, 240))
    mapping = load_mapping(write_mapping(tmp_path, mapping_text(separate_depth=True)))
    summary = import_bags([bag.path], mapping, tmp_path / "run")
    assert summary.bags[0].registered
    obs = open_trial(tmp_path / "run" / "trials" / "bag-t001.mcap").observations()["front"]
    clean = bag.clean_depth_m[1]
    both = (obs.depth_m > 0) & (clean > 0)
    assert obs.depth_m.shape == (480, 640)
    assert both.sum() / (clean > 0).sum() > 0.8
    assert np.median(np.abs(obs.depth_m[both] - clean[both])) < 0.005


def test_depth_that_cannot_be_registered_stops_the_import(tmp_path, scenes):
    bag = make_bag(tmp_path, scenes, depth_size=(320, 240), depth_tf=False)
    mapping = load_mapping(write_mapping(tmp_path, mapping_text(separate_depth=True)))
    with pytest.raises(BagError, match="cannot be registered to colour"):
        import_bags([bag.path], mapping, tmp_path / "run")
    assert _left_behind(tmp_path) == []


def test_a_bag_without_camera_info_is_refused_and_nothing_is_written(tmp_path, scenes):
    bag = make_bag(tmp_path, scenes, camera_info=False)
    mapping = load_mapping(write_mapping(tmp_path, mapping_text()))
    with pytest.raises(BagError, match=f"{COLOR_INFO_TOPIC}.*no camera info"):
        import_bags([bag.path], mapping, tmp_path / "run")
    assert _left_behind(tmp_path) == []


def test_an_unknown_encoding_is_refused_by_name(tmp_path, scenes):
    bag = make_bag(tmp_path, scenes, color_encoding="yuv422")
    mapping = load_mapping(write_mapping(tmp_path, mapping_text()))
    with pytest.raises(BagError, match="unknown colour encoding 'yuv422'"):
        import_bags([bag.path], mapping, tmp_path / "run")
    assert _left_behind(tmp_path) == []


def test_a_mapping_that_names_a_missing_topic_is_refused(tmp_path, default_bags):
    bag = default_bags["mcap"]
    text = mapping_text().replace(ALIGNED_DEPTH_INFO_TOPIC, "/camera/camera/depth/nowhere")
    mapping = load_mapping(write_mapping(tmp_path, text))
    with pytest.raises(BagError, match=r"\[camera\] depth_info names /camera/camera/depth/nowhere"):
        import_bags([bag.path], mapping, tmp_path / "run")
    assert _left_behind(tmp_path) == []


def test_a_failure_midway_leaves_nothing(tmp_path, scenes):
    """The second bag fails only while its images stream (no depth image within the tolerance of any
    colour image: its depth runs half a colour frame behind), after the first bag's trials were written:
    they must not survive either."""
    good = make_bag(tmp_path, scenes, name="good")
    bad = make_bag(tmp_path, scenes, name="bad", depth_hz=30.0, depth_offset_ms=16.5, jitter_ms=0.0)
    text = mapping_text().replace(
        'world_frame = "base_link"', 'world_frame = "base_link"\npair_tolerance_ms = 10.0'
    )
    mapping = load_mapping(write_mapping(tmp_path, text))
    with pytest.raises(BagError, match="has a depth image within 10 ms"):
        import_bags([good.path, bad.path], mapping, tmp_path / "run")
    assert _left_behind(tmp_path) == []


def test_an_existing_run_folder_is_never_overwritten(tmp_path, default_bags):
    bag = default_bags["mcap"]
    mapping = load_mapping(write_mapping(tmp_path, mapping_text()))
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "keep.txt").write_text("earlier work")
    with pytest.raises(BagError, match="already exists"):
        import_bags([bag.path], mapping, tmp_path / "run")
    assert (tmp_path / "run" / "keep.txt").read_text() == "earlier work"


def test_instructions_from_a_sidecar_and_time_windows(tmp_path, scenes):
    bag = make_bag(tmp_path, scenes, instruction_topic=False, storage="sqlite3")
    start = bag.instruction_ns[0] - int(0.3 * NS_PER_S)
    (tmp_path / "said.csv").write_text(
        "time_s,text,kind\n"
        f"{bag.instruction_ns[0] / 1e9:.6f},{NAMING_TEXT},naming\n"
        f'{bag.instruction_ns[1] / 1e9:.6f},"{PLACE_TEXT}",manipulation\n',
        encoding="utf-8",
    )
    text = mapping_text(
        instruction='sidecar = "said.csv"', split='"windows"', windows="[[0.0, 1.0], [1.0, 2.2]]"
    )
    mapping = load_mapping(write_mapping(tmp_path, text))
    summary = import_bags([bag.path], mapping, tmp_path / "run")
    index = pd.read_parquet(tmp_path / "run" / "trials.parquet")
    assert list(index["text"]) == [NAMING_TEXT, PLACE_TEXT] and summary.trials == 2
    first = open_trial(tmp_path / "run" / "trials" / "bag-t000.mcap")
    assert first.start_time_ns >= start - NS_PER_S // 2
    assert first.end_time_ns < start + NS_PER_S + NS_PER_S // 2  # the window's end cut the trial


def test_several_bags_make_one_run(tmp_path, scenes):
    bags = [
        make_bag(tmp_path, scenes, name=f"trial_{i:02d}", storage=s)
        for i, s in enumerate(("mcap", "sqlite3"))
    ]
    mapping = load_mapping(write_mapping(tmp_path, mapping_text()))
    summary = import_bags([b.path for b in bags], mapping, tmp_path / "run")
    index = pd.read_parquet(tmp_path / "run" / "trials.parquet")
    assert summary.trials == 4 and index["trial_id"].is_unique
    assert index["table_scene_id"].nunique() == 2
    assert [b.storage for b in summary.bags] == ["mcap", "sqlite3"]
