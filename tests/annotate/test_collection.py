"""Collection: people write instructions for a dataset's scenes in Label Studio; a pull feeds
`nametk data import`, and the imported set is an eval set that `nametk run` accepts."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from tests.annotate.conftest import LabelStudioSession
from toolkit.annotate import configs
from toolkit.annotate.connection import Connection
from toolkit.annotate.push import find_project
from toolkit.annotate.results import rectangle_result
from toolkit.cli import app

runner = CliRunner()
WRITTEN = "lege die 🍋 Dose auf das Tablett"


def _boxes(eval_set: Path, scene_dir: str, view: str) -> dict[int, list[float]]:
    meta = json.loads((eval_set / scene_dir / f"{view}.json").read_text(encoding="utf-8"))
    return {int(b["index"]): b["box_xyxy"] for b in meta["boxes"]}


def test_collected_instructions_become_an_eval_set_that_nametk_run_accepts(
    label_studio: LabelStudioSession,
    admin: Connection,
    annotators: list[Connection],
    eval_set: Path,
    tmp_path: Path,
) -> None:
    from toolkit.dataset.reader import open_dataset
    from toolkit.trials.pipeline import load_pipeline
    from toolkit.trials.run import open_eval_set, plan_tasks

    creds = ["--credentials", str(label_studio.credentials_file)]
    pushed = runner.invoke(
        app,
        [
            "annotate",
            "push",
            str(eval_set),
            "--collect",
            "--per-scene",
            "2",
            "--no-progress",
            "--files-root",
            str(label_studio.files_root),
            *creds,
        ],
    )
    assert pushed.exit_code == 0, pushed.output
    assert "2 new, 0 updated, 0 unchanged tasks; 0 predictions added" in pushed.output
    project = find_project(admin, "collection", eval_set)
    assert project is not None
    (task, _) = sorted(admin.tasks(project), key=lambda t: str(t["data"]["nametk_key"]))
    data = task["data"]
    assert set(configs.COLLECTION_VIEWS) <= set(data)
    dataset = open_dataset(eval_set)
    scene_dir = str(dataset.scene_row(str(data["scene_id"]))["dir"])
    seen = _boxes(eval_set, scene_dir, "left")
    src, dst = sorted(seen)[:2]
    nudge = [1.5, -1.0, 0.5, 2.0]  # a person's box is never the exact visible box
    result = [
        {
            "id": "w",
            "from_name": configs.WRITTEN,
            "to_name": "front",
            "type": "textarea",
            "value": {"text": [WRITTEN]},
        },
        rectangle_result(
            "a",
            "src",
            [v + d for v, d in zip(seen[src], nudge, strict=True)],
            (640, 480),
            from_name=configs.view_boxes("left"),
            to_name="left",
        ),
        rectangle_result(
            "b", "dst", seen[dst], (640, 480), from_name=configs.view_boxes("left"), to_name="left"
        ),
    ]
    annotators[1].annotate(int(task["id"]), result)
    out = tmp_path / "collected"
    pulled = runner.invoke(app, ["annotate", "pull", str(eval_set), "--collect", "--out", str(out), *creds])
    assert pulled.exit_code == 0, pulled.output
    assert "1 collected instructions" in pulled.output
    (row,) = [json.loads(line) for line in (out / "collected.jsonl").read_text(encoding="utf-8").splitlines()]
    assert row["text"] == WRITTEN and row["view"] == "left"
    assert (row["src_index"], row["dst_index"]) == (src, dst) and row["condition"] == "without_naming"

    human = tmp_path / "human"
    imported = runner.invoke(
        app,
        [
            "data",
            "import",
            "--dataset",
            str(eval_set),
            "--file",
            str(out / "collected.jsonl"),
            "--out",
            str(human),
        ],
    )
    assert imported.exit_code == 0, imported.output
    pipeline_file = tmp_path / "human.toml"
    pipeline_file.write_text(
        f'[eval_set]\npath = "{human}"\n[conditions]\nrun = ["without_naming"]\n', encoding="utf-8"
    )
    pipeline = load_pipeline(pipeline_file)
    found = open_eval_set(pipeline)
    assert found is not None
    tasks = plan_tasks(found, pipeline, tmp_path / "run", "r", {})
    (trial,) = [t for task_ in tasks for t in task_.trials]
    assert trial.instruction["text"] == WRITTEN and trial.kind == "manipulation"
    assert (trial.instruction["src_index"], trial.instruction["dst_index"]) == (src, dst)
