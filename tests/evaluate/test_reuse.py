"""What replayed trials share (`toolkit.evaluate.reuse`): the same outputs as computing everything anew."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from toolkit.evaluate.reuse import SharedEmbeddings, SharedLooks, observation_key
from toolkit.recording.reader import open_trial

RUN = Path(__file__).parents[2] / "reports" / "ci_run"  # a real recorded run (13 trials)
CHECKPOINTS = Path(__file__).parents[2] / "toolkit" / "checkpoints"


def _observations() -> list[object]:
    """The right camera's observation of two trials of one table scene, and a naming scene's view."""
    return [
        open_trial(RUN / "trials" / "e0000-p00.mcap").observations()["right"],
        open_trial(RUN / "trials" / "e0000-w01.mcap").observations()["right"],
        open_trial(RUN / "trials" / "e0000-n0-name.mcap").observations()["front"],
    ]


def test_one_camera_of_one_table_scene_is_perceived_once() -> None:
    from toolkit.trials.system import perceive

    same_a, same_b, other = _observations()
    assert observation_key(same_a) == observation_key(same_b)  # type: ignore[arg-type]
    assert observation_key(same_a) != observation_key(other)  # type: ignore[arg-type]
    looks = SharedLooks(max_observations=1)
    first = looks.seen(same_a)  # type: ignore[arg-type]
    again = looks.seen(same_b)  # type: ignore[arg-type]
    assert again.observation is same_b and again.proposals is first.proposals  # this trial's time kept
    assert [p.box_xyxy for p in again.proposals] == [p.box_xyxy for p in perceive(same_b).proposals]  # type: ignore[arg-type]
    looks.seen(other)  # type: ignore[arg-type]
    looks.seen(same_a)  # type: ignore[arg-type]  # dropped for `other` (one kept at most): perceived anew
    assert (looks.perceived, looks.reused) == (3, 1)


def test_moved_camera_is_another_observation() -> None:
    obs, _, _ = _observations()
    moved = dataclasses.replace(obs, world_from_camera=np.asarray(obs.world_from_camera) + 1e-9)  # type: ignore[type-var]
    assert observation_key(moved) != observation_key(obs)  # type: ignore[arg-type]


def test_shared_embeddings_are_the_embedders_for_that_batch() -> None:
    from toolkit.matcher.checkpoint import load_embedder
    from toolkit.trials.system import croppable, perceive

    embedder = load_embedder(CHECKPOINTS / "matcher")
    seen = perceive(_observations()[0])  # type: ignore[arg-type]
    from toolkit.perception.crops import crop_object

    obs = seen.observation
    crops = [
        crop_object(
            obs.rgb,
            obs.depth_m,
            seen.proposals[i].box_xyxy,
            intrinsics=obs.intrinsics,
            mask=seen.proposals[i].mask,
        )
        for i in croppable(seen)
    ]
    shared = SharedEmbeddings(embedder)
    assert shared.model_id == embedder.model_id
    first = shared.embed(crops)
    first[:] = 0  # a copy: changing it changes nothing kept
    again = shared.embed(crops)
    np.testing.assert_array_equal(again, embedder.embed(crops))
    np.testing.assert_array_equal(shared.embed(crops[:1]), embedder.embed(crops[:1]))
    assert (shared.computed, shared.reused) == (2, 1)


@pytest.fixture(scope="module")
def with_naming_task() -> object:
    """Part of the recorded run's with-naming task: the naming trials of Danielle and PepperCake, then
    two pick-and-place trials through the right camera (one names both, one names objects not named)."""
    from toolkit.evaluate.evaluate import plan_replay
    from toolkit.evaluate.replay import ReplayConfig

    config = ReplayConfig(imdetr_dir=str(CHECKPOINTS / "imdetr"), matcher_dir=str(CHECKPOINTS / "matcher"))
    (task,) = plan_replay(RUN, config, ("with_naming",))
    keep = ("e0000-n0-name", "e0000-n1-name", "e0000-w01", "e0000-w00")
    files = sorted((f for f in task.files if f[0] in keep), key=lambda f: keep.index(f[0]))
    return dataclasses.replace(task, files=tuple(files))


def test_a_replay_with_reuse_gives_every_row_of_one_without(
    with_naming_task: object, caplog: pytest.LogCaptureFixture
) -> None:
    """Every row field equal, bit for bit, and reuse did happen: of each naming trial's text in its 4
    views, of the right camera's observation, of its candidates' embeddings for the two names."""
    import logging

    from toolkit.evaluate.replay import ReplayTask, _replay_file, replay_task
    from toolkit.matcher.matching import FewShotMatcher
    from toolkit.matcher.memory import ObjectMemory
    from toolkit.trials.system import System

    task = with_naming_task
    assert isinstance(task, ReplayTask)
    with caplog.at_level(logging.DEBUG, logger="toolkit.evaluate.replay"):
        shared = replay_task(task)
    imdetr, embedder = task.config.models()
    with ObjectMemory(":memory:") as memory:
        system = System(imdetr, FewShotMatcher(embedder, memory))
        named: dict[int, bool] = {}
        plain = [_replay_file(RUN / file, kind, system, named, task.config) for _, kind, file in task.files]
    for a, b in zip(shared, plain, strict=True):
        assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True), a["trial_id"]
    assert {r["status"] for r in shared} == {"evaluated"}
    assert "9 observations perceived, 1 reused" in caplog.text  # 8 naming views, the right camera
    assert "candidate crops embedded 9 times, reused 1" in caplog.text  # 8 memorised views, 1 view
