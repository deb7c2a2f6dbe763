"""`nametk evaluate` on imported trials that people annotated: built from the metadata and the label,
replayed through the shipped models, SR from the annotated outcome where the choice did not change."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import pandas as pd
import pytest
from typer.testing import CliRunner

from tests.ros2.annotator import drawn_boxes, naming_label, place_label
from tests.ros2.conftest import mapping_text, write_mapping
from toolkit.annotate.schema import ReviewLabel
from toolkit.annotate.sources import source_id
from toolkit.annotate.store import Candidate, open_store
from toolkit.cli import app
from toolkit.sim.scene import SceneSpec

NAMING, PLACE = "bag-t000", "bag-t001"
ANA = "ana@example.org"


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory, default_bags: dict[str, Any]) -> Path:
    from toolkit.ros2.importer import import_bags
    from toolkit.ros2.mapping import load_mapping

    tmp = tmp_path_factory.mktemp("annotated")
    import_bags([default_bags["mcap"].path], load_mapping(write_mapping(tmp, mapping_text())), tmp / "robot")
    return tmp / "robot"


@pytest.fixture(scope="module")
def boxes(scenes: tuple[SceneSpec, SceneSpec]) -> tuple[dict[str, Any], dict[str, Any]]:
    return drawn_boxes(scenes[0]), drawn_boxes(scenes[1])


def _evaluate(
    run: Path, folder: Path, labels: dict[str, ReviewLabel]
) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Evaluate `run` with `labels` (trial id -> label) filed by ana in `folder`, as a pull files them."""
    from toolkit.evaluate.evaluate import evaluate_run
    from toolkit.evaluate.replay import ReplayConfig
    from toolkit.trials.pipeline import parse_pipeline
    from toolkit.trials.run import checkpoint_dirs

    store = open_store(
        folder / "labels", kind="review", source=source_id(run), source_path=str(run), project={}
    )
    store.add([Candidate(k, ANA, "review", v, {"annotation": n}) for n, (k, v) in enumerate(labels.items())])
    dirs = checkpoint_dirs(parse_pipeline("", source="-"))
    config = ReplayConfig(
        imdetr_dir=str(dirs["imdetr"]),
        matcher_dir=str(dirs["matcher"]),
        annotations_dir=str(folder / "labels"),
    )
    table, metrics = evaluate_run(run, folder / "eval", config, workers=1, progress=False)
    return table.set_index("trial_id"), metrics


def _unknown(value: object) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value))


def _failed(value: object) -> bool:
    """A known failure (not an unknown outcome)."""
    return not _unknown(value) and not bool(value)


def test_a_failure_the_person_saw_is_the_verdict_of_an_unchanged_choice(run, boxes, tmp_path):
    named, table = boxes
    place = place_label(table["cracker_box"], table["cardboard_box"], table["tissue_box"], "grasp failed")
    rows, metrics = _evaluate(run, tmp_path, {NAMING: naming_label(named["cracker_box"]), PLACE: place})
    row = rows.loc[PLACE]
    assert row["boxes_ok"] and row["naming_ok"] and row["recorded_reason"] == "grasp failed"
    assert _failed(row["success"]) and row["reason"] == "grasp failed"
    assert metrics["failures"]["with_naming/manipulation"] == {"grasp failed": 1}


@pytest.mark.parametrize(
    ("change", "why"),
    [
        ({"dst": "tissue_box"}, "the person meant the tissue box; the replay chose the cardboard box"),
        ({"outcome": "wrong match"}, "the robot acted on an object the label does not mark"),
        ({"outcome": None}, "nobody said what the robot did"),
    ],
)
def test_sr_is_unknown_where_the_choice_changed_or_the_outcome_does_not_say(
    run, boxes, tmp_path, change, why
):
    named, table = boxes
    dst = change.get("dst", "cardboard_box")
    other = "cardboard_box" if dst == "tissue_box" else "tissue_box"
    place = place_label(table["cracker_box"], table[dst], table[other], change.get("outcome", "success"))
    rows, metrics = _evaluate(run, tmp_path, {NAMING: naming_label(named["cracker_box"]), PLACE: place})
    row = rows.loc[PLACE]
    assert _unknown(row["success"]) and row["reason"] == "unknown", why
    assert bool(row["boxes_ok"]) == (dst == "cardboard_box") and row["class_ok"]  # judged by the label
    assert metrics["rates"]["with_naming/manipulation"]["all"]["sr_unknown"] == 1


def test_a_naming_the_label_judges_failed_fails_the_pick_and_place_that_uses_the_name(run, boxes, tmp_path):
    _, table = boxes
    wrong = naming_label((10.0, 10.0, 60.0, 60.0))  # the person says the object was elsewhere
    place = place_label(table["cracker_box"], table["cardboard_box"], table["tissue_box"], "success")
    rows, _ = _evaluate(run, tmp_path, {NAMING: wrong, PLACE: place})
    assert _failed(rows.loc[NAMING, "success"]) and rows.loc[NAMING, "reason"] == "wrong object"
    assert _failed(rows.loc[PLACE, "naming_ok"])
    assert _failed(rows.loc[PLACE, "success"]) and rows.loc[PLACE, "reason"] == "naming failed earlier"


def test_a_pick_and_place_whose_naming_nobody_annotated_has_sr_unknown(run, boxes, tmp_path):
    _, table = boxes
    place = place_label(table["cracker_box"], table["cardboard_box"], table["tissue_box"], "success")
    rows, metrics = _evaluate(run, tmp_path, {PLACE: place})
    assert rows.loc[NAMING, "gt_source"] == "none" and rows.loc[NAMING, "reason"] == "no ground truth"
    assert rows.loc[PLACE, "gt_source"] == f"annotation:{ANA}"
    # The unjudged naming still filled the memory, so the name was found (BR of the system) ...
    assert rows.loc[PLACE, "boxes_ok"] and metrics["annotated_by_people"]["trials"] == 1
    # ... but whether that naming succeeded is unknown, and so is the success that needs it.
    assert _unknown(rows.loc[PLACE, "naming_ok"]) and _unknown(rows.loc[PLACE, "success"])


def test_a_label_without_a_class_is_an_error_for_that_trial(run, boxes, tmp_path):
    named, _ = boxes
    label = dataclasses.replace(naming_label(named["cracker_box"]), instruction_class=None)
    rows, metrics = _evaluate(run, tmp_path, {NAMING: label})
    assert rows.loc[NAMING, "status"] == "error" and "marks no instruction class" in rows.loc[NAMING, "error"]
    assert [e["trial_id"] for e in metrics["errors"]] == [NAMING]


def test_evaluate_names_an_annotations_folder_that_is_not_one_and_writes_nothing(run, tmp_path):
    result = CliRunner().invoke(
        app, ["evaluate", str(run), "--annotations", str(tmp_path / "nope"), "--out", str(tmp_path / "eval")]
    )
    assert result.exit_code == 1 and "is not an annotations folder" in result.output
    assert not (tmp_path / "eval").exists()


def test_evaluate_help_says_where_the_annotations_are_found_by_default() -> None:
    result = CliRunner().invoke(app, ["evaluate", "--help"], env={"COLUMNS": "200"})
    assert result.exit_code == 0
    assert "--annotations" in result.output and "annotations/<RUN_DIR's folder name>/" in result.output
