"""Push a recorded run, annotate it through the API as two annotators would, pull, compare."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from tests.annotate.conftest import LabelStudioSession
from toolkit.annotate.connection import Connection
from toolkit.annotate.push import find_project
from toolkit.annotate.results import review_result
from toolkit.annotate.schema import LabeledBox, LabeledSpan, ReviewLabel
from toolkit.annotate.store import read_store
from toolkit.cli import app

runner = CliRunner()


def _cli(session: LabelStudioSession, *args: str) -> str:
    result = runner.invoke(app, ["annotate", *args, "--credentials", str(session.credentials_file)])
    assert result.exit_code == 0, result.output
    assert session.credentials.token not in result.output
    return result.output


def _push(session: LabelStudioSession, source: Path, *extra: str) -> str:
    return _cli(
        session, "push", str(source), "--files-root", str(session.files_root), "--no-progress", *extra
    )


@pytest.fixture(scope="module")
def pushed(label_studio: LabelStudioSession, recorded_run: Path) -> tuple[str, str]:
    return _push(label_studio, recorded_run), _push(label_studio, recorded_run)


def _tasks(admin: Connection, run: Path) -> dict[str, dict[str, object]]:
    project = find_project(admin, "review", run)
    assert project is not None
    return {str(t["data"]["nametk_key"]): t for t in admin.tasks(project)}


def test_a_push_makes_one_task_per_trial_and_a_second_push_duplicates_nothing(
    pushed: tuple[str, str], admin: Connection, recorded_run: Path
) -> None:
    first, second = pushed
    assert "2 new, 0 updated, 0 unchanged tasks; 2 predictions added" in first
    assert "0 new, 0 updated, 2 unchanged tasks; 0 predictions added" in second
    tasks = _tasks(admin, recorded_run)
    assert sorted(tasks) == ["t0-name-cola_can", "t0-w00"]
    project = find_project(admin, "review", recorded_run)
    assert project is not None
    predictions = admin.predictions(project)
    assert len(predictions) == 2
    assert all(p["model_version"].startswith("nametk system imdetr:") for p in predictions)


def test_the_prediction_is_the_systems_reading_and_the_image_is_served(
    pushed: tuple[str, str], admin: Connection, label_studio: LabelStudioSession, recorded_run: Path
) -> None:
    import httpx

    tasks = _tasks(admin, recorded_run)
    task = tasks["t0-w00"]
    data = task["data"]
    assert isinstance(data, dict) and data["text"] == "put Bob on the wooden tray"
    assert data["outcomes"] == [] and data["outcome_prompt"] == ""  # physics judged it: no outcome asked
    project = find_project(admin, "review", recorded_run)
    assert project is not None
    (pred,) = [p for p in admin.predictions(project) if p["task"] == task["id"]]
    spans = {r["value"]["text"]: r["value"]["labels"] for r in pred["result"] if r["type"] == "labels"}
    assert spans == {"Bob": ["name"], "the wooden tray": ["dst"]}
    boxes = [r for r in pred["result"] if r["type"] == "rectanglelabels"]
    assert sorted(b["value"]["rectanglelabels"][0] for b in boxes) == ["dst", "src"]
    relations = [r for r in pred["result"] if r["type"] == "relation"]
    assert len(relations) == 2  # each phrase linked to its box
    image = httpx.get(
        f"{admin.url}{data['image']}", headers={"Authorization": f"Token {label_studio.credentials.token}"}
    )
    assert image.status_code == 200 and image.content[:8] == b"\x89PNG\r\n\x1a\n"


def _label(
    text: str,
    cls: str,
    ambiguity: str,
    spans: list[tuple[str, str, int | None]],
    boxes: list[tuple[str, tuple[float, float, float, float]]],
) -> ReviewLabel:
    return ReviewLabel(
        text=text,
        view="front",
        image_size=(640, 480),
        instruction_class=cls,
        ambiguity=ambiguity,
        spans=tuple(LabeledSpan(text.index(p), text.index(p) + len(p), p, t, b) for p, t, b in spans),
        boxes=tuple(LabeledBox(label, box) for label, box in boxes),
    )


NAMING = "the name of the cola can is Bob"
PLACE = "put Bob on the wooden tray"
LABELS = {
    # annotator 0 reads both as the generator does; annotator 1 calls the pick-and-place unsupported
    0: {
        "t0-name-cola_can": _label(
            NAMING,
            "naming-object",
            "unambiguous",
            [("the cola can", "object_to_be_named", 0), ("Bob", "name", None)],
            [("object_to_be_named", (368.0, 227.0, 427.0, 330.5))],
        ),
        "t0-w00": _label(
            PLACE,
            "pick-and-place",
            "unambiguous",
            [("Bob", "name", 0), ("the wooden tray", "dst", 1)],
            [("src", (141.0, 238.0, 209.0, 341.0)), ("dst", (337.0, 198.0, 569.0, 377.0))],
        ),
    },
    1: {
        "t0-name-cola_can": _label(
            NAMING,
            "naming-object",
            "unambiguous",
            [("the cola can", "object_to_be_named", 0), ("Bob", "name", None)],
            [("object_to_be_named", (367.0, 228.0, 428.0, 331.0))],
        ),
        "t0-w00": _label(
            PLACE,
            "instruction-not-supported",
            "unambiguous",
            [("the wooden tray", "dst", 0)],
            [("dst", (340.0, 200.0, 560.0, 380.0))],
        ),
    },
}


@pytest.fixture(scope="module")
def annotated(
    pushed: tuple[str, str], annotators: list[Connection], admin: Connection, recorded_run: Path
) -> dict[tuple[int, str], int]:
    tasks = _tasks(admin, recorded_run)
    return {
        (who, key): annotators[who].annotate(int(tasks[key]["id"]), review_result(label))  # type: ignore[arg-type]
        for who, by_key in LABELS.items()
        for key, label in by_key.items()
    }


def test_pull_gives_back_each_annotators_labels_in_pixels_and_python_offsets(
    annotated: dict[tuple[int, str], int],
    label_studio: LabelStudioSession,
    recorded_run: Path,
    tmp_path: Path,
) -> None:
    out = tmp_path / "ann"
    output = _cli(label_studio, "pull", str(recorded_run), "--out", str(out))
    assert "4 annotations of 2 tasks by 2 annotator(s): 4 new, 0 revised, 0 unchanged" in output
    store = read_store(out)
    assert sorted(p.name for p in out.glob("*.jsonl")) == ["ana@example.org.jsonl", "ben@example.org.jsonl"]
    latest = store.latest()
    for who, email in ((0, "ana@example.org"), (1, "ben@example.org")):
        for key, label in LABELS[who].items():
            got = latest[key][email].label
            assert got == label, (who, key)
    again = _cli(label_studio, "pull", str(recorded_run), "--out", str(out))
    assert "0 new, 0 revised, 4 unchanged" in again


def test_an_edit_in_label_studio_is_a_new_revision_and_the_old_one_stays(
    annotated: dict[tuple[int, str], int],
    annotators: list[Connection],
    label_studio: LabelStudioSession,
    recorded_run: Path,
    tmp_path: Path,
) -> None:
    out = tmp_path / "ann"
    _cli(label_studio, "pull", str(recorded_run), "--out", str(out))
    before = (out / "ben@example.org.jsonl").read_text(encoding="utf-8")
    fixed = LABELS[0]["t0-w00"]
    annotators[1].update_annotation(annotated[(1, "t0-w00")], review_result(fixed))
    output = _cli(label_studio, "pull", str(recorded_run), "--out", str(out))
    assert "0 new, 1 revised, 3 unchanged" in output
    after = (out / "ben@example.org.jsonl").read_text(encoding="utf-8")
    assert after.startswith(before)  # what was pulled before is kept as it was
    revisions = [json.loads(line) for line in after.splitlines() if json.loads(line)["key"] == "t0-w00"]
    assert [r["revision"] for r in revisions] == [1, 2]
    assert revisions[0]["label"]["instruction_class"] == "instruction-not-supported"
    assert revisions[1]["label"]["instruction_class"] == "pick-and-place"
    assert read_store(out).latest()["t0-w00"]["ben@example.org"].label == fixed
    annotators[1].update_annotation(annotated[(1, "t0-w00")], review_result(LABELS[1]["t0-w00"]))


def test_agreement_compares_the_two_annotators(
    annotated: dict[tuple[int, str], int],
    label_studio: LabelStudioSession,
    recorded_run: Path,
    tmp_path: Path,
) -> None:
    from toolkit.boxes import iou_xyxy

    out = tmp_path / "ann"
    _cli(label_studio, "pull", str(recorded_run), "--out", str(out))
    result = runner.invoke(
        app, ["annotate", "agreement", str(recorded_run), "--annotations", str(out), "--json"]
    )
    assert result.exit_code == 0, result.output
    found = json.loads(result.output)
    assert found["items"] == 2 and found["annotators"] == ["ana@example.org", "ben@example.org"]
    # class: agree on 1 of 2; chance (1/2 * 1/2 for naming-object) = 1/4 -> (1/2 - 1/4) / (3/4)
    assert found["instruction_class"]["method"] == "cohen"
    assert found["instruction_class"]["kappa"] == pytest.approx(1 / 3)
    assert found["ambiguity"]["kappa"] is None  # one category everywhere: undefined
    assert found["spans"]["f1"] == pytest.approx(6 / 7)  # 4 of 4 spans match, then 2 of 3
    ious = [
        iou_xyxy((368.0, 227.0, 427.0, 330.5), (367.0, 228.0, 428.0, 331.0)),
        iou_xyxy((337.0, 198.0, 569.0, 377.0), (340.0, 200.0, 560.0, 380.0)),
    ]
    assert found["boxes"]["pairs"] == 2
    assert found["boxes"]["mean_iou"] == pytest.approx(sum(ious) / 2)
