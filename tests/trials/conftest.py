"""Shared set-up of the trial tests: a pipeline, run folders, the hand-built naming case."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from toolkit.sim.catalog import Catalog, default_catalog
from toolkit.trials.pipeline import Pipeline, parse_pipeline
from toolkit.trials.records import SceneTask, TrialResult, TrialSpec
from toolkit.trials.run import checkpoint_dirs, provenance

PIPELINE_TEXT = """
[eval_set]
seed = 11
scenes = 1
per_scene = 2
[recording]
execution_hz = 2.0
[run]
workers = 1
"""


@pytest.fixture(scope="session")
def catalog() -> Catalog:
    return default_catalog()


@pytest.fixture(scope="session")
def pipeline() -> Pipeline:
    return parse_pipeline(PIPELINE_TEXT, source="test.toml")


def scene_task(
    run_dir: Path,
    pipeline: Pipeline,
    trials: list[TrialSpec],
    *,
    condition: str = "with_naming",
    **recording: object,
) -> SceneTask:
    """A scene task as the driver plans one (run_dir gets a run.json-free layout: the worker needs none)."""
    import dataclasses

    if recording:
        pipeline = dataclasses.replace(
            pipeline, recording=dataclasses.replace(pipeline.recording, **recording)
        )
    prov = provenance(pipeline, checkpoint_dirs(pipeline))
    return SceneTask(
        str(run_dir), "test-run", "t0", condition, tuple(trials), pipeline, tuple(sorted(prov.items()))
    )


def outcome_of(run_dir: Path, trial_id: str) -> dict[str, object]:
    from toolkit.recording.reader import open_trial

    (outcome,) = open_trial(run_dir / "trials" / f"{trial_id}.mcap").json_messages("/trial/outcome")
    return outcome


def row_of(run_dir: Path, trial_id: str) -> dict[str, object]:
    return dict(json.loads((run_dir / "trials" / f"{trial_id}.json").read_text(encoding="utf-8")))


def run_named(
    tmp: Path, pipeline: Pipeline, catalog: Catalog, *, shown: str
) -> tuple[Path, list[TrialResult]]:
    """The hand-built naming case: name the cola can "Bob" (showing `shown`), then put Bob on the tray."""
    from tests.trials import scenes
    from toolkit.trials.run import run_scene_task

    table = scenes.table_scene(catalog)
    specs = [
        scenes.naming_spec(tmp / "scenes", catalog, table, shown=shown),
        scenes.place_spec(tmp / "scenes", table, view="front"),
    ]
    run_dir = tmp / "run"
    return run_dir, run_scene_task(scene_task(run_dir, pipeline, specs))


@pytest.fixture(scope="session")
def named_right(
    tmp_path_factory: pytest.TempPathFactory, pipeline: Pipeline, catalog: Catalog
) -> tuple[Path, list[TrialResult]]:
    """The naming case done right, run once per session (naming succeeds, the pick-and-place too)."""
    return run_named(tmp_path_factory.mktemp("right"), pipeline, catalog, shown="cola_can")
