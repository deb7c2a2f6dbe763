"""`nametk evaluate` judges annotated trials by people's labels (gt_source) and counts them."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import pytest

from toolkit.annotate.schema import LabeledBox, LabeledSpan, ReviewLabel
from toolkit.annotate.sources import source_id
from toolkit.annotate.store import Candidate, open_store
from toolkit.recording.reader import open_trial


def _config():  # type: ignore[no-untyped-def]
    from toolkit.evaluate.replay import ReplayConfig
    from toolkit.trials.pipeline import parse_pipeline
    from toolkit.trials.run import checkpoint_dirs

    dirs = checkpoint_dirs(parse_pipeline("", source="-"))
    return ReplayConfig(imdetr_dir=str(dirs["imdetr"]), matcher_dir=str(dirs["matcher"]))


def _annotate(run: Path, root: Path, dst_index: int) -> None:
    """ana's label of the pick-and-place: Bob onto object `dst_index`, boxes a little off the sim's."""
    trial = open_trial(run / "trials" / "t0-w00.mcap")
    truth = trial.json_messages("/ground_truth")[0]["views"]["front"]
    box = {int(b["index"]): [float(v) for v in b["box_xyxy"]] for b in truth}
    text = "put Bob on the wooden tray"
    nudged = [tuple(v + 1.0 for v in box[i]) for i in (0, dst_index)]
    label = ReviewLabel(
        text,
        "front",
        (640, 480),
        "pick-and-place",
        "unambiguous",
        (LabeledSpan(4, 7, "Bob", "name", 0), LabeledSpan(11, 26, "the wooden tray", "dst", 1)),
        (LabeledBox("src", nudged[0]), LabeledBox("dst", nudged[1])),  # type: ignore[arg-type]
    )
    store = open_store(root, kind="review", source=source_id(run), source_path=str(run), project={})
    store.add([Candidate("t0-w00", "ana@example.org", "review", label, {"annotation": dst_index})])


@pytest.fixture()
def run_copy(tmp_path: Path, recorded_run: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.chdir(tmp_path)  # annotations/<run>/ is looked up under the working directory
    copy = tmp_path / "run"
    shutil.copytree(recorded_run, copy)
    return copy


def test_annotated_trials_are_judged_by_the_label_and_counted(run_copy: Path, tmp_path: Path) -> None:
    from toolkit.evaluate.evaluate import evaluate_run

    _annotate(run_copy, tmp_path / "annotations" / "run", dst_index=1)  # agrees with the sim
    table, metrics = evaluate_run(run_copy, tmp_path / "eval", _config(), workers=1, progress=False)
    rows = table.set_index("trial_id")
    assert rows.loc["t0-w00", "gt_source"] == "annotation:ana@example.org"
    assert rows.loc["t0-name-cola_can", "gt_source"] == "sim"
    assert bool(rows.loc["t0-w00", "success"]) and bool(rows.loc["t0-w00", "boxes_ok"])
    assert metrics["annotated_by_people"]["trials"] == 1
    assert metrics["annotated_by_people"]["by_annotator"] == {"ana@example.org": 1}


def test_an_annotation_naming_another_destination_changes_the_verdict(run_copy: Path, tmp_path: Path) -> None:
    from toolkit.evaluate.evaluate import evaluate_run

    _annotate(run_copy, tmp_path / "annotations" / "run", dst_index=2)  # the person meant the soda can
    table, _ = evaluate_run(run_copy, tmp_path / "eval", _config(), workers=1, progress=False)
    row = table.set_index("trial_id").loc["t0-w00"]
    assert row["gt_source"] == "annotation:ana@example.org"
    assert not bool(row["boxes_ok"])  # the system's dst box is the tray's, not the annotated one
    # The recorded physics judged Bob on the tray: for this pair the outcome is unknown, not guessed.
    assert row["success"] is None or (isinstance(row["success"], float) and math.isnan(row["success"]))
    assert row["reason"] == "unknown"
