"""Real-robot trials through Label Studio: import a bag, push, annotate as a person would (with the
outcome no physics judged), pull, evaluate; the rates and gt_source come from the person's labels."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from tests.annotate.conftest import LabelStudioSession
from tests.ros2.annotator import drawn_boxes, imported_paper_run, naming_label, paper_scenes, place_label
from toolkit.annotate.connection import Connection
from toolkit.annotate.push import find_project
from toolkit.annotate.results import review_result
from toolkit.annotate.schema import MANIPULATION_FAILURES, NAMING_FAILURES
from toolkit.boxes import iou_xyxy
from toolkit.cli import app
from toolkit.sim.scene import SceneSpec

runner = CliRunner()
ANA = "ana@example.org"


def _cli(session: LabelStudioSession, *args: str) -> str:
    result = runner.invoke(app, ["annotate", *args, "--credentials", str(session.credentials_file)])
    assert result.exit_code == 0, result.output
    return result.output


@pytest.fixture(scope="module")
def scenes() -> tuple[SceneSpec, SceneSpec]:
    return paper_scenes()


@pytest.fixture(scope="module")
def robot_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return imported_paper_run(tmp_path_factory.mktemp("real"))


def test_an_imported_run_is_annotated_with_outcomes_in_label_studio_and_evaluated_by_them(
    label_studio: LabelStudioSession,
    admin: Connection,
    annotators: list[Connection],
    robot_run: Path,
    scenes: tuple[SceneSpec, SceneSpec],
    tmp_path: Path,
) -> None:
    root = str(label_studio.files_root)
    output = _cli(label_studio, "push", str(robot_run), "--files-root", root, "--no-progress")
    assert "2 new, 0 updated, 0 unchanged tasks; 0 predictions added" in output  # no system reading recorded
    project = find_project(admin, "review", robot_run)
    assert project is not None
    tasks = {str(t["data"]["nametk_key"]): t for t in admin.tasks(project)}
    assert sorted(tasks) == ["bag-t000", "bag-t001"]
    offered = {key: [o["value"] for o in t["data"]["outcomes"]] for key, t in tasks.items()}
    assert offered == {
        "bag-t000": ["success", *NAMING_FAILURES],
        "bag-t001": ["success", *MANIPULATION_FAILURES],
    }
    assert all(t["data"]["outcome_prompt"] for t in tasks.values())

    # ana watched both trials: the cracker box was named RainbowPup, then placed on the cardboard box.
    alone, table = scenes
    named, on_table = drawn_boxes(alone), drawn_boxes(table)
    labels = {
        "bag-t000": naming_label(named["cracker_box"]),
        "bag-t001": place_label(on_table["cracker_box"], on_table["cardboard_box"], on_table["tissue_box"]),
    }
    for key, label in labels.items():
        annotators[0].annotate(int(tasks[key]["id"]), review_result(label))
    out = tmp_path / "labels"
    output = _cli(label_studio, "pull", str(robot_run), "--out", str(out))
    assert "2 annotations of 2 tasks by 1 annotator(s): 2 new" in output
    pulled = [json.loads(line) for line in (out / f"{ANA}.jsonl").read_text(encoding="utf-8").splitlines()]
    assert {r["key"]: r["label"]["outcome"] for r in pulled} == {"bag-t000": "success", "bag-t001": "success"}
    assert {r["schema_version"] for r in pulled} == {2}

    eval_dir = tmp_path / "eval"
    args = ["--annotations", str(out), "--out", str(eval_dir), "--workers", "1", "--no-progress"]
    result = runner.invoke(app, ["evaluate", str(robot_run), *args])
    assert result.exit_code == 0, result.output
    assert "judged by people's labels: 2 of 2 trials" in result.output
    rows = pd.read_parquet(eval_dir / "trials.parquet").set_index("trial_id")
    assert set(rows["gt_source"]) == {f"annotation:{ANA}"}
    naming, place = rows.loc["bag-t000"], rows.loc["bag-t001"]
    assert naming["class_ok"] and naming["phrases_ok"] and naming["boxes_ok"] and naming["success"]
    # The replayed choice is the annotated pair (IoU > 0.5 with each drawn box): the outcome ana saw stands.
    chosen, drawn = json.loads(place["boxes"]), json.loads(place["gt_boxes"])
    assert all(iou_xyxy(chosen[r], drawn[r]) > 0.5 for r in ("src", "dst"))
    assert place["class_ok"] and place["phrases_ok"] and place["boxes_ok"] and place["naming_ok"]
    assert place["success"] and place["recorded_success"] and place["ambiguity"] == "multiple_candidates"
    metrics = json.loads((eval_dir / "metrics.json").read_text(encoding="utf-8"))
    assert metrics["annotated_by_people"]["by_annotator"] == {ANA: 2}
    for key in ("with_naming/naming", "with_naming/manipulation"):
        rates = metrics["rates"][key]["all"]
        assert [(rates[m]["k"], rates[m]["n"]) for m in ("ICR", "PR", "BR", "SR")] == [(1, 1)] * 4, key
        assert rates["sr_unknown"] == 0
    assert metrics["rates"]["with_naming/manipulation"]["ambiguous"]["SR"]["n"] == 1
