"""Naming then manipulating by name on a hand-built scene, in real MuJoCo with the shipped models."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.trials import scenes
from tests.trials.conftest import outcome_of, row_of, run_named, scene_task
from toolkit.matcher.memory import ObjectMemory
from toolkit.sim.catalog import Catalog
from toolkit.sim.scene import SceneSpec
from toolkit.trials.pipeline import Pipeline
from toolkit.trials.records import TrialResult
from toolkit.trials.run import run_scene_task


def test_a_named_object_is_picked_by_its_name(named_right: tuple[Path, list[TrialResult]]) -> None:
    run_dir, (naming, manipulation) = named_right
    assert naming.kind == "naming" and naming.success, naming
    assert manipulation.success and manipulation.executed and manipulation.physical_success, manipulation
    assert manipulation.naming_ok is True
    targets = outcome_of(run_dir, manipulation.trial_id)["details"]["targets"]  # type: ignore[index]
    assert targets["src"]["source"] == "matcher" and targets["src"]["phrase"] == scenes.NAME
    assert targets["dst"]["source"] == "imdetr"
    # The row on disk is the one returned, and the memory holds the name with its four views.
    assert row_of(run_dir, manipulation.trial_id) == manipulation.to_dict()
    with ObjectMemory(run_dir / "memory" / "t0.sqlite") as memory:
        views = memory.views(scenes.NAME)
    assert sorted(v.metadata["view"] for v in views) == ["back", "front", "left", "right"]
    assert {v.metadata["trial_id"] for v in views} == {naming.trial_id}


def test_naming_the_wrong_object_fails_the_manipulation_at_the_match(
    tmp_path: Path, pipeline: Pipeline, catalog: Catalog
) -> None:
    # The user shows the soda can while saying "the cola can is Bob": the robot remembers the soda
    # can, and "put Bob on the wooden tray" picks it.
    run_dir, (naming, manipulation) = run_named(tmp_path, pipeline, catalog, shown="soda_can")
    assert naming.success  # the naming itself did what it was shown
    assert not manipulation.success and manipulation.reason == "wrong match"
    targets = outcome_of(run_dir, manipulation.trial_id)["details"]["targets"]  # type: ignore[index]
    soda = scenes.index_of(scenes.table_scene(catalog), "soda_can")
    assert targets["src"]["judged_object_index"] == soda
    assert manipulation.physical_success is False


def test_a_name_that_was_never_stored_fails_as_naming_failed_earlier(
    tmp_path: Path, pipeline: Pipeline, catalog: Catalog
) -> None:
    table = scenes.table_scene(catalog)
    spec = scenes.place_spec(tmp_path / "scenes", table, view="front")
    (result,) = run_scene_task(scene_task(tmp_path / "run", pipeline, [spec]))
    assert not result.success and result.reason == "naming failed earlier"
    assert result.naming_ok is False and not result.executed
    details = outcome_of(tmp_path / "run", spec.trial_id)["details"]
    assert "no object named 'Bob'" in details["plan_problem"]  # type: ignore[index]


def test_replaying_the_recorded_observation_gives_the_recorded_prediction(
    named_right: tuple[Path, list[TrialResult]],
) -> None:
    from toolkit.model.records import Prediction
    from toolkit.recording.reader import open_trial
    from toolkit.trials.run import _models
    from toolkit.trials.system import System, perceive

    run_dir, (_, manipulation) = named_right
    log = open_trial(run_dir / manipulation.file)
    (recorded,) = log.json_messages("/imdetr/prediction")
    observation = log.observations()[manipulation.view]
    seen = perceive(observation)
    assert seen.boxes.tolist() == recorded["proposals_xyxy"]
    assert log.metadata["kind"] == "manipulation" and log.metadata["trial_id"] == manipulation.trial_id
    imdetr, _ = _models(*_checkpoint_dirs())
    again = System(imdetr).read(seen, log.json_messages("/trial/instruction")[0]["text"])
    assert again.to_dict() == Prediction.from_dict(recorded).to_dict()


def _checkpoint_dirs() -> tuple[str, str]:
    from toolkit.trials.pipeline import parse_pipeline
    from toolkit.trials.run import checkpoint_dirs

    dirs = checkpoint_dirs(parse_pipeline("", source="-"))
    return str(dirs["imdetr"]), str(dirs["matcher"])


def test_a_manipulation_recording_holds_every_topic(named_right: tuple[Path, list[TrialResult]]) -> None:
    from toolkit.recording.reader import open_trial

    run_dir, (naming, manipulation) = named_right
    log = open_trial(run_dir / manipulation.file)
    counts = log.topic_counts()
    view = manipulation.view
    for topic in (
        "/trial/instruction",
        f"/camera/{view}/rgb",
        f"/camera/{view}/depth",
        f"/camera/{view}/calibration",
        "/imdetr/prediction",
        "/matcher/scores",
        "/ground_truth",
        "/trial/outcome",
    ):
        assert counts.get(topic) == 1, (topic, counts)
    episode = outcome_of(run_dir, manipulation.trial_id)["details"]["episode"]  # type: ignore[index]
    # Joint states at the controller's hook rate (every 20 steps of 2 ms), film at 2 Hz of sim time.
    assert counts["/robot/joint_states"] == pytest.approx(episode["sim_s"] / 0.04, rel=0.05)
    assert counts[f"/execution/{view}/image"] == pytest.approx(episode["sim_s"] * 2.0, abs=2)
    assert counts["/tf"] >= counts["/robot/joint_states"]
    states = log.json_messages("/robot/joint_states")
    assert len(states[0]["positions"]) == 9 and states[0]["names"][0] == "robot:panda0_joint1"
    truth = log.json_messages("/ground_truth")[0]
    assert truth["instruction"]["src_index"] == SceneSpec.from_dict(truth["scene"]).catalog_ids.index(
        "cola_can"
    )
    naming_log = open_trial(run_dir / naming.file)
    assert naming_log.topic_counts()["/memory/events"] == 4
    assert sorted(naming_log.observations()) == ["back", "front", "left", "right"]
    assert all(np.all(o.depth_m >= 0) for o in naming_log.observations().values())


def test_a_naming_read_as_another_class_stores_nothing(
    tmp_path: Path, pipeline: Pipeline, catalog: Catalog
) -> None:
    import dataclasses

    table = scenes.table_scene(catalog)
    spec = scenes.naming_spec(tmp_path / "scenes", catalog, table, shown="cola_can")
    # What the user said was a request to move something, not a naming.
    text = "put the cola can on the tray"
    spec = dataclasses.replace(spec, instruction={**spec.instruction, "text": text, "spans": []})
    run_dir = tmp_path / "run"
    (result,) = run_scene_task(scene_task(run_dir, pipeline, [spec]))
    assert not result.success and result.reason == "wrong class"
    assert result.predicted_class == "pick-and-place"
    with ObjectMemory(run_dir / "memory" / "t0.sqlite") as memory:
        assert len(memory) == 0
