"""Importing people's instructions: rows checked first, output in the dataset format, nothing lost."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from tests.dataset.conftest import digest
from toolkit.dataset.importer import import_instructions
from toolkit.dataset.reader import open_dataset
from toolkit.errors import DatasetError

TEXT = "put the thing on the other thing"


def _csv(path: Path, rows: list[dict[str, object]]) -> Path:
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=sorted({k for r in rows for k in r}))
        writer.writeheader()
        writer.writerows(rows)
    return path


def _spans() -> str:
    return json.dumps(
        [
            {"start": 4, "end": 13, "entity_type": "src", "object_index": 0},
            {"start": 17, "end": 32, "entity_type": "dst", "object_index": 1},
        ]
    )


def test_csv_and_jsonl_rows_become_a_dataset(reference_dataset: Path, tmp_path: Path) -> None:
    source = open_dataset(reference_dataset)
    two_objects = next(s for s in source.scene_ids if source.scene_row(s)["n_objects"] >= 2)
    rows = [
        {
            "scene_id": two_objects,
            "text": TEXT,
            "spans": _spans(),
            "src_index": 0,
            "dst_index": 1,
            "ambiguity": "multiple_candidates",
            "condition": "without_naming",
        },
        {
            "scene_id": "s000000",
            "text": "balance it on your head",
            "instruction_class": "instruction-not-supported",
        },
    ]
    out = tmp_path / "human"
    manifest = import_instructions(reference_dataset, _csv(tmp_path / "a.csv", rows), out_dir=out)
    assert manifest.counts["instructions"] == 2
    imported = open_dataset(out)
    first, second = imported.iter_instructions()
    assert (first.text, first.ambiguity, first.src_index, first.meta["condition"]) == (
        TEXT,
        "multiple_candidates",
        0,
        "without_naming",
    )
    assert [s.text_in(first.text) for s in first.spans] == ["the thing", "the other thing"]
    assert second.instruction_class == "instruction-not-supported"
    assert imported.view_frame(first.scene_id, first.view).rgb.shape == (120, 160, 3)
    jsonl = tmp_path / "b.jsonl"
    jsonl.write_text(json.dumps({"scene_id": "s000003", "text": "pick it", "view": "back"}) + "\n")
    import_instructions(reference_dataset, jsonl, out_dir=out)
    again = open_dataset(out)
    assert len(again) == 3 and len(again.manifest.shards) == 2
    assert [i.view for i in again.iter_instructions()][-1] == "back"


@pytest.mark.parametrize(
    ("row", "problem"),
    [
        ({"scene_id": "s424242", "text": TEXT}, "row 2: unknown scene id 's424242'"),
        (
            {
                "scene_id": "s000000",
                "text": TEXT,
                "spans": json.dumps([{"start": 4, "end": 99, "entity_type": "src"}]),
            },
            r"row 2: span 0 \[4, 99\) is out of range for a text of 32 characters",
        ),
        (
            {"scene_id": "s000000", "text": TEXT, "instruction_class": "dance"},
            "row 2: unknown instruction class",
        ),
        ({"scene_id": "s000000", "text": TEXT, "spans": "[{"}, "row 2: spans is not valid JSON"),
        ({"scene_id": "s000000", "text": TEXT, "src_index": 40}, "row 2: src_index 40 is out of range"),
    ],
)
def test_a_bad_row_is_named_and_nothing_is_lost(
    reference_dataset: Path, tmp_path: Path, row: dict[str, object], problem: str
) -> None:
    out = tmp_path / "human"
    good = {"scene_id": "s000000", "text": "pick it"}
    import_instructions(reference_dataset, _csv(tmp_path / "ok.csv", [good]), out_dir=out)
    before = digest(out)
    with pytest.raises(DatasetError, match=problem):
        import_instructions(reference_dataset, _csv(tmp_path / "bad.csv", [good, row]), out_dir=out)
    assert digest(out) == before


def test_unsupported_files_are_refused(reference_dataset: Path, tmp_path: Path) -> None:
    (tmp_path / "rows.xlsx").write_text("x")
    with pytest.raises(DatasetError, match="unsupported file type"):
        import_instructions(reference_dataset, tmp_path / "rows.xlsx", out_dir=tmp_path / "o")
    with pytest.raises(DatasetError, match="generated dataset"):
        import_instructions(
            reference_dataset,
            _csv(tmp_path / "a.csv", [{"scene_id": "s000000", "text": "x"}]),
            out_dir=reference_dataset,
        )


def test_naming_rows_keep_their_object_name_and_annotations(reference_dataset: Path, tmp_path: Path) -> None:
    text = "this one is Zoë"
    row = {
        "scene_id": "s000000",
        "text": text,
        "instruction_class": "naming-object",
        "spans": [
            {"start": 0, "end": 8, "entity_type": "object_to_be_named", "object_index": 0},
            {"start": 12, "end": 15, "entity_type": "name", "object_index": 0},
        ],
        "named_index": 0,
        "name": "Zoë",
        "condition": "with_naming",
        "meta": {"families": ["terse"], "note": "deictic"},
    }
    jsonl = tmp_path / "n.jsonl"
    jsonl.write_text(json.dumps(row, ensure_ascii=False) + "\n", encoding="utf-8")
    import_instructions(reference_dataset, jsonl, out_dir=tmp_path / "o")
    (ins,) = open_dataset(tmp_path / "o").iter_instructions()
    assert (ins.named_index, ins.name, ins.meta["families"], ins.meta["source"]) == (
        0,
        "Zoë",
        ["terse"],
        "imported",
    )
    bad = tmp_path / "bad.jsonl"
    bad.write_text(json.dumps({**row, "meta": {"condition": "x"}}) + "\n", encoding="utf-8")
    with pytest.raises(DatasetError, match="row 1: meta may not set condition"):
        import_instructions(reference_dataset, bad, out_dir=tmp_path / "o2")
