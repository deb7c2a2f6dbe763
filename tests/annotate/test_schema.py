"""The schema's records round-trip, reject what is malformed, and match annotations/SCHEMA.md."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from toolkit.annotate.configs import ANNOTATIONS_DIR
from toolkit.annotate.schema import (
    SCHEMA_VERSION,
    CollectedLabel,
    LabeledBox,
    LabeledSpan,
    ReviewLabel,
    Revision,
)
from toolkit.errors import AnnotationError

TEXT = "put 🦔 Ёжик on the 杯子"


def _label() -> ReviewLabel:
    return ReviewLabel(
        TEXT,
        "front",
        (640, 480),
        "pick-and-place",
        "multiple_candidates",
        (LabeledSpan(4, 10, "🦔 Ёжик", "src", 0),),
        (LabeledBox("src", (1.0, 2.0, 30.5, 40.25)), LabeledBox("candidate", (50, 50, 60, 70))),
    )


def test_revisions_round_trip_through_their_dicts() -> None:
    rev = Revision("t1", "ana@example.org", 1, "review", _label(), {"annotation": 3})
    assert Revision.from_dict(rev.to_dict()) == rev
    assert rev.to_dict()["label"]["target_guessed"] is True
    collected = Revision(
        "s#0", "ben", 2, "collection", CollectedLabel("put it there", "left", (640, 480)), {}
    )
    assert Revision.from_dict(collected.to_dict()) == collected


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"instruction_class": "dance"}, "unknown instruction class"),
        ({"spans": (LabeledSpan(4, 9, "🦔 Ёжик", "src"),)}, "does not match the text"),
        ({"spans": (LabeledSpan(4, 10, "🦔 Ёжик", "src", 5),)}, "refers to box 5"),
        ({"boxes": (LabeledBox("src", (0, 0, 1, 1)), LabeledBox("src", (2, 2, 3, 3)))}, "more than one src"),
    ],
)
def test_malformed_labels_are_refused(change: dict[str, object], message: str) -> None:
    with pytest.raises(AnnotationError, match=message):
        dataclasses.replace(_label(), **change)  # type: ignore[arg-type]


def test_an_inverted_box_and_a_newer_schema_are_refused() -> None:
    with pytest.raises(AnnotationError, match="x1 > x0"):
        LabeledBox("dst", (10, 10, 5, 20))
    raw = Revision("t1", "a", 1, "review", _label()).to_dict()
    with pytest.raises(AnnotationError, match=f"schema version {SCHEMA_VERSION + 1}"):
        Revision.from_dict({**raw, "schema_version": SCHEMA_VERSION + 1})


def test_the_schema_document_names_every_field() -> None:
    doc = (ANNOTATIONS_DIR / "SCHEMA.md").read_text(encoding="utf-8")
    keys = set(_label().to_dict()) | set(Revision("t", "a", 1, "review", _label()).to_dict())
    keys |= set(CollectedLabel("x", "left", (1, 1)).to_dict()) | {
        "start",
        "end",
        "entity_type",
        "box",
        "label",
    }
    missing = [k for k in sorted(keys) if f"`{k}`" not in doc]
    assert not missing, f"annotations/SCHEMA.md does not document {missing}"


def test_an_outcome_round_trips_and_an_unknown_one_is_refused() -> None:
    judged = dataclasses.replace(_label(), outcome="grasp failed")
    assert Revision.from_dict(Revision("t1", "a", 1, "review", judged).to_dict()).label == judged
    with pytest.raises(AnnotationError, match="unknown outcome 'it fell over'"):
        dataclasses.replace(_label(), outcome="it fell over")


def test_a_version_1_revision_reads_as_one_whose_outcome_was_not_marked() -> None:
    raw = Revision("t1", "a", 1, "review", _label()).to_dict()
    del raw["label"]["outcome"]
    old = Revision.from_dict({**raw, "schema_version": 1})
    assert old.label.outcome is None and old.label == _label()


def _judged_reasons(module: str, function: str) -> list[str]:
    """The reasons a judge's `first_failure` list names, in its order, read from its source."""
    import ast
    import inspect
    from importlib import import_module

    tree = ast.parse(inspect.getsource(getattr(import_module(module), function)))
    call = next(
        n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, "id", "") == "first_failure"
    )
    assert isinstance(call.args[0], ast.List)
    return [ast.literal_eval(pair.elts[0]) for pair in call.args[0].elts]  # type: ignore[attr-defined]


def test_the_outcomes_a_person_marks_are_the_judges_reasons_in_pipeline_order() -> None:
    from toolkit.annotate.schema import MANIPULATION_FAILURES, NAMING_FAILURES, outcomes_of

    assert list(MANIPULATION_FAILURES) == _judged_reasons("toolkit.trials.manipulation", "judge_manipulation")
    assert list(NAMING_FAILURES) == _judged_reasons("toolkit.trials.naming", "_verdict")
    assert outcomes_of("naming") == ("success", *NAMING_FAILURES)


def test_a_folder_pulled_with_version_1_is_read_and_kept_as_it_was(tmp_path: Path) -> None:
    import json

    from toolkit.annotate.store import Candidate, open_store, read_store

    open_store(tmp_path, kind="review", source="run:r", source_path="r", project={})
    manifest = json.loads((tmp_path / "manifest.json").read_text(encoding="utf-8"))
    (tmp_path / "manifest.json").write_text(json.dumps({**manifest, "schema_version": 1}), encoding="utf-8")
    old = Revision("t1", "a", 1, "review", _label(), {"annotation": 1}).to_dict()
    del old["label"]["outcome"]
    before = json.dumps({**old, "schema_version": 1}) + "\n"
    (tmp_path / "a.jsonl").write_text(before, encoding="utf-8")
    store = read_store(tmp_path)
    assert store.latest()["t1"]["a"].label.outcome is None
    judged = dataclasses.replace(_label(), outcome="success")
    report = store.add([Candidate("t1", "a", "review", judged, {"annotation": 1})])
    assert report.revised == 1
    after = (tmp_path / "a.jsonl").read_text(encoding="utf-8")
    assert after.startswith(before) and json.loads(after.splitlines()[1])["schema_version"] == SCHEMA_VERSION
    assert read_store(tmp_path).manifest["schema_version"] == SCHEMA_VERSION  # older toolkits refuse it now
    assert read_store(tmp_path).latest()["t1"]["a"].label == judged
