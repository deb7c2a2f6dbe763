"""What a push sends: review items from a run folder or a dataset, collection items from a dataset.

- A run folder (`trials.parquet`): one item per finished trial; the image is the instruction
  view's RGB as the system saw it (written once as PNG under RUN/label_studio/, since Label Studio
  serves files, not MCAP); the prediction is the system's reading from the recording: I-MDETR's
  class and phrases on that view, and each role's chosen box (I-MDETR's for a typed phrase, the
  matcher's for a name), from `/imdetr/prediction` and `/trial/outcome`. Nothing of the
  simulator's truth is sent. A trial whose recorded outcome nobody judged (`success` null: one
  imported from a real robot's bag) also asks the annotator for its outcome, among success and the
  failure kinds of its trial kind (`schema.outcomes_of`).
- A dataset (`manifest.json`): one item per instruction with its view's stored PNG; the
  prediction is the dataset's own labels (generated or imported), for a person to check.
- Collection: one item per table scene and slot, with every view.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from toolkit.annotate.schema import TARGET_ROLES, LabeledBox, LabeledSpan, ReviewLabel, outcomes_of
from toolkit.errors import AnnotationError

IMAGES_DIR = "label_studio"


@dataclass(frozen=True)
class ReviewItem:
    """One review task: `key` is the trial id (run) or instruction id (dataset)."""

    key: str
    text: str
    view: str
    image: Path
    image_size: tuple[int, int]
    title: str
    meta: dict[str, str] = field(default_factory=dict)
    prediction: ReviewLabel | None = None
    model_version: str = ""
    score: float | None = None
    outcomes: tuple[str, ...] = ()  # the outcomes to choose from ((): none is asked)


@dataclass(frozen=True)
class CollectionItem:
    """One collection task: a table scene's views, `slot` counting the instructions asked for it."""

    key: str
    scene_id: str
    images: dict[str, Path]
    image_sizes: dict[str, tuple[int, int]]
    title: str


def source_kind(path: Path) -> str:
    """ "run" or "dataset"; AnnotationError for anything else."""
    from toolkit.dataset.layout import MANIFEST
    from toolkit.trials.index import INDEX_FILE

    if (path / INDEX_FILE).is_file():
        return "run"
    if (path / MANIFEST).is_file():
        return "dataset"
    raise AnnotationError(
        f"{path} is neither a run folder ({INDEX_FILE}, from `nametk run`) nor a dataset ({MANIFEST})"
    )


def source_id(path: Path) -> str:
    """What identifies a run or a dataset across pushes: the run id (run.json, else the first
    trial's metadata), or the dataset's absolute path."""
    if source_kind(path) == "dataset":
        return f"dataset:{path.resolve()}"
    from toolkit.trials.index import RUN_FILE

    run_file = path / RUN_FILE
    if run_file.is_file():
        run_id = json.loads(run_file.read_text(encoding="utf-8")).get("run_id")
        if run_id:
            return f"run:{run_id}"
    return f"run:{path.resolve()}"


# ---- runs -----------------------------------------------------------------------------------------


def run_items(run_dir: Path) -> Iterator[ReviewItem]:
    """Review items of a run's finished trials, in trial-id order (writes their PNGs once)."""
    from toolkit.recording.reader import open_trial
    from toolkit.trials.index import read_index

    index = read_index(run_dir)
    finished = index[index["status"] == "finished"].sort_values("trial_id")
    for row in finished.itertuples():
        trial = open_trial(run_dir / str(row.file))
        yield _trial_item(trial, run_dir)


def _trial_item(trial: Any, run_dir: Path) -> ReviewItem:
    import cv2

    from toolkit.recording import schema

    meta = trial.metadata
    trial_id, view, text = meta["trial_id"], meta["view"], meta["text"]
    image = run_dir / IMAGES_DIR / f"{trial_id}.{view}.png"
    first = next(iter(trial.messages([schema.rgb_topic(view)])), None)
    if first is None:
        raise AnnotationError(f"{trial.path}: no image of the instruction's view {view!r}")
    rgb = first.data
    if not image.is_file():
        image.parent.mkdir(parents=True, exist_ok=True)
        tmp = image.with_name(image.stem + ".tmp.png")
        cv2.imwrite(str(tmp), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        tmp.replace(image)
    size = (int(rgb.shape[1]), int(rgb.shape[0]))
    prediction, score = _system_reading(trial, text, view, size)
    hashes = json.loads(meta.get("checkpoints") or "{}")
    version = " ".join(f"{k}:{str(v)[:10]}" for k, v in sorted(hashes.items()))
    recorded: dict[str, Any] = next(iter(trial.json_messages("/trial/outcome")), {})
    unjudged = "success" in recorded and recorded["success"] is None
    return ReviewItem(
        key=trial_id,
        text=text,
        view=view,
        image=image,
        image_size=size,
        title=f"{trial_id} · {meta['kind']} · {meta['condition']} · {view} view",
        meta={k: str(meta.get(k, "")) for k in ("run_id", "kind", "condition", "scene_id", "instruction_id")},
        prediction=prediction,
        model_version=f"nametk system {version}".strip(),
        score=score,
        outcomes=outcomes_of(str(meta["kind"])) if unjudged else (),
    )


def _system_reading(
    trial: Any, text: str, view: str, size: tuple[int, int]
) -> tuple[ReviewLabel | None, float | None]:
    predictions = [p for p in trial.json_messages("/imdetr/prediction") if p.get("view") == view]
    if not predictions:
        return None, None
    pred = predictions[0]
    spans = [
        (int(p["start"]), int(p["end"]), str(p["entity_type"]), p.get("box_xyxy"))
        for p in pred.get("phrases", [])
    ]
    outcome: dict[str, Any] = next(iter(trial.json_messages("/trial/outcome")), {})
    chosen = ((outcome.get("details") or {}).get("targets")) or {}
    boxes: list[LabeledBox] = []
    links: dict[int, int] = {}
    for role, target in chosen.items():
        if role in TARGET_ROLES and target and target.get("box_xyxy"):
            boxes.append(LabeledBox(role, tuple(target["box_xyxy"])))  # type: ignore[arg-type]
            for k, (start, end, _, _) in enumerate(spans):
                if text[start:end] == target.get("phrase") and k not in links:
                    links[k] = len(boxes) - 1
                    break
    boxed = {b.label for b in boxes}
    for k, (_, _, entity_type, box) in enumerate(spans):
        if entity_type in TARGET_ROLES and entity_type not in boxed and box and k not in links:
            boxes.append(LabeledBox(entity_type, tuple(box)))
            boxed.add(entity_type)
            links[k] = len(boxes) - 1
    label = ReviewLabel(
        text=text,
        view=view,
        image_size=size,
        instruction_class=str(pred["instruction_class"]),
        ambiguity=None,
        spans=tuple(
            LabeledSpan(start, end, text[start:end], entity_type, links.get(k))
            for k, (start, end, entity_type, _) in enumerate(spans)
        ),
        boxes=tuple(boxes),
    )
    return label, float((pred.get("class_probs") or {}).get(pred["instruction_class"], 0.0)) or None


# ---- datasets -------------------------------------------------------------------------------------


def _view_file(dataset: Any, scene_id: str, view: str) -> tuple[Path, tuple[int, int], dict[str, Any]]:
    from toolkit.dataset.layout import view_files
    from toolkit.dataset.scene_files import read_view_meta

    row = dataset.scene_row(scene_id)
    meta = read_view_meta(dataset.root, str(row["dir"]), view)
    size = (int(meta["intrinsics"]["width"]), int(meta["intrinsics"]["height"]))
    return (dataset.root / view_files(str(row["dir"]), view)["rgb"]).resolve(), size, meta


def dataset_items(dataset_dir: Path) -> Iterator[ReviewItem]:
    """Review items of a dataset's instructions, its own labels as the prediction."""
    from toolkit.dataset.reader import open_dataset
    from toolkit.dataset.scene_files import boxes_from_meta
    from toolkit.dataset.tables import instruction_from_row

    dataset = open_dataset(dataset_dir)
    for row in dataset.iter_rows():
        instruction = instruction_from_row(row)
        image, size, meta = _view_file(dataset, instruction.scene_id, instruction.view)
        seen = {b.index: b.box_xyxy for b in boxes_from_meta(meta)}
        roles = {
            "src": instruction.src_index,
            "dst": instruction.dst_index,
            "object_to_be_named": instruction.named_index,
        }
        boxes = [LabeledBox(role, seen[i]) for role, i in roles.items() if i is not None and i in seen]
        box_of = {roles[b.label]: k for k, b in enumerate(boxes)}
        spans = tuple(
            LabeledSpan(
                s.start, s.end, s.text_in(instruction.text), s.entity_type, box_of.get(s.object_index)
            )
            for s in instruction.spans
        )
        key = str(row["instruction_id"])
        yield ReviewItem(
            key=key,
            text=instruction.text,
            view=instruction.view,
            image=image,
            image_size=size,
            title=f"{key} · {row['condition'] or 'training'} · {instruction.view} view",
            meta={"scene_id": instruction.scene_id, "condition": str(row["condition"])},
            prediction=ReviewLabel(
                text=instruction.text,
                view=instruction.view,
                image_size=size,
                instruction_class=instruction.instruction_class,
                ambiguity=instruction.ambiguity,
                spans=spans,
                boxes=tuple(boxes),
            ),
            model_version=f"dataset labels ({dataset.manifest.kind})",
        )


def collection_items(dataset_dir: Path, *, per_scene: int) -> Iterator[CollectionItem]:
    """`per_scene` collection items for each table scene of a dataset (naming scenes are left out)."""
    from toolkit.annotate.configs import COLLECTION_VIEWS
    from toolkit.dataset.reader import open_dataset

    dataset = open_dataset(dataset_dir)
    for scene_id in dataset.scene_ids:
        row = dataset.scene_row(scene_id)
        if row["kind"] != "table":
            continue
        missing = [v for v in COLLECTION_VIEWS if v not in row["views"]]
        if missing:
            raise AnnotationError(
                f"scene {scene_id!r} of {dataset_dir} lacks the view(s) {', '.join(missing)} the collection "
                "config shows"
            )
        files = {v: _view_file(dataset, scene_id, v) for v in COLLECTION_VIEWS}
        for slot in range(per_scene):
            yield CollectionItem(
                key=f"{scene_id}#{slot}",
                scene_id=scene_id,
                images={v: f[0] for v, f in files.items()},
                image_sizes={v: f[1] for v, f in files.items()},
                title=f"scene {scene_id} · instruction {slot + 1} of {per_scene}",
            )
