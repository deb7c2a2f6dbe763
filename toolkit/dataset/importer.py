"""Importing instructions written by people (e.g. collected in Label Studio) for existing scenes.

Input: CSV (header row) or JSONL (one object per line) with columns
`scene_id`, `text` and optionally `instruction_class` (default
pick-and-place), `spans` (JSON list of {start, end, entity_type,
object_index}; Python character offsets, end exclusive), `src_index`,
`dst_index`, `named_index` (the object a naming instruction names), `name`
(the name it gives or uses), `ambiguity` (default unambiguous), `view`
(default: the first view of the scene where every target is seen),
`condition`, `instruction_id`, and `meta` (a JSON object of free
annotations kept in the instruction's `meta`, e.g. a phrasing family).

Every row is checked before anything is written; problems raise one
DatasetError naming each bad row (data row numbers start at 1) and what is
wrong. The output is a dataset in the usual format: a new shard per import,
holding the instructions and a copy of the scenes they are about (those the
output does not hold yet), moved into place only when complete, so an
existing output loses nothing.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from toolkit.dataset.layout import (
    INSTRUCTIONS_TABLE,
    MANIFEST,
    SCENES_TABLE,
    SHARDS,
    scene_rel_dir,
    shard_name,
)
from toolkit.dataset.manifest import Manifest, ShardEntry
from toolkit.dataset.reader import Dataset, open_dataset
from toolkit.dataset.scene_files import boxes_from_meta, read_view_meta
from toolkit.dataset.tables import (
    CONDITIONS,
    INSTRUCTIONS_SCHEMA,
    SCENES_SCHEMA,
    instruction_row,
    write_table_atomic,
)
from toolkit.errors import DatasetError
from toolkit.language.records import (
    AMBIGUITY_LABELS,
    ENTITY_TYPES,
    INSTRUCTION_CLASSES,
    EntitySpan,
    Instruction,
)

KNOWN_COLUMNS = frozenset(
    {
        "scene_id",
        "text",
        "instruction_class",
        "spans",
        "src_index",
        "dst_index",
        "named_index",
        "name",
        "ambiguity",
        "view",
        "condition",
        "instruction_id",
        "meta",
    }
)
# Keys the importer itself writes into an instruction's meta.
_RESERVED_META = frozenset({"source", "instruction_id", "condition"})
_MAX_REPORTED = 10


class _RowError(Exception):
    """One row's problem (collected, then reported together as a DatasetError)."""


def read_rows(path: Path) -> list[dict[str, Any]]:
    """The rows of a CSV or JSONL file as dicts (empty CSV cells dropped)."""
    path = Path(path)
    suffix = path.suffix.lower()
    try:
        if suffix == ".csv":
            with path.open(newline="", encoding="utf-8") as handle:
                return [
                    {k: v for k, v in row.items() if k and v not in (None, "")}
                    for row in csv.DictReader(handle)
                ]
        if suffix in (".jsonl", ".ndjson"):
            return list(_jsonl(path))
    except OSError as exc:
        raise DatasetError(f"cannot read {path}: {exc}") from exc
    raise DatasetError(f"{path}: unsupported file type {suffix!r} (use .csv or .jsonl)")


def _jsonl(path: Path) -> Iterator[dict[str, Any]]:
    with path.open(encoding="utf-8") as handle:
        for number, line in enumerate((ln for ln in handle if ln.strip()), start=1):
            try:
                raw = json.loads(line)
            except json.JSONDecodeError as exc:
                raise DatasetError(f"{path}: row {number} is not valid JSON: {exc}") from exc
            if not isinstance(raw, dict):
                raise DatasetError(f"{path}: row {number} is not a JSON object")
            yield raw


def import_instructions(dataset_dir: Path, file: Path, *, out_dir: Path) -> Manifest:
    """Import the rows of `file` about scenes of `dataset_dir` into `out_dir` (created or appended to)."""
    source = open_dataset(dataset_dir)
    rows = read_rows(file)
    if not rows:
        raise DatasetError(f"{file} holds no rows")
    instructions = _validate(rows, source, file)
    out_dir = Path(out_dir)
    manifest = _output_manifest(out_dir, source)
    index = len(manifest.shards)
    held = set(manifest.completed_scene_ids)
    new_scenes = sorted({i.scene_id for i in instructions} - held)
    tmp = out_dir / SHARDS / f".{shard_name(index)}.tmp"
    if tmp.exists():
        shutil.rmtree(tmp)
    scene_rows = [_copy_scene(source, sid, tmp, shard_name(index)) for sid in new_scenes]
    prefix = f"imp{index:03d}"
    instruction_rows = [
        instruction_row(
            ins,
            instruction_id=str(ins.meta.pop("instruction_id", "") or f"{prefix}-{k:05d}"),
            condition=str(ins.meta.pop("condition", "")),
        )
        for k, ins in enumerate(instructions)
    ]
    write_table_atomic(tmp / SCENES_TABLE, scene_rows, SCENES_SCHEMA)
    write_table_atomic(tmp / INSTRUCTIONS_TABLE, instruction_rows, INSTRUCTIONS_SCHEMA)
    os.replace(tmp, out_dir / SHARDS / shard_name(index))
    manifest.config.setdefault("imports", []).append(str(file))
    manifest.add_shard(
        ShardEntry(name=shard_name(index), scene_ids=tuple(new_scenes), instructions=len(instruction_rows)),
        scene_rows,
        instruction_rows,
    )
    manifest.complete = True
    manifest.save(out_dir)
    return manifest


def _output_manifest(out_dir: Path, source: Dataset) -> Manifest:
    if (out_dir / MANIFEST).exists():
        manifest = Manifest.load(out_dir)
        if manifest.kind != "imported":
            raise DatasetError(f"{out_dir} is a {manifest.kind} dataset; imports go to their own directory")
        return manifest
    if out_dir.exists() and any(out_dir.iterdir()):
        raise DatasetError(f"{out_dir} exists, is not empty and has no {MANIFEST}: refusing to write into it")
    (out_dir / SHARDS).mkdir(parents=True, exist_ok=True)
    manifest = Manifest(
        kind="imported", config={"source_dataset": str(source.root), "imports": []}, seed=source.manifest.seed
    )
    manifest.save(out_dir)
    return manifest


def _copy_scene(source: Dataset, scene_id: str, tmp_shard: Path, shard: str) -> dict[str, Any]:
    row = dict(source.scene_row(scene_id))
    rel = scene_rel_dir(shard, scene_id)
    target = tmp_shard / rel.split("/", 2)[2]
    shutil.copytree(source.root / str(row["dir"]), target)
    row["dir"] = rel
    return row


def _validate(rows: list[dict[str, Any]], source: Dataset, file: Path) -> list[Instruction]:
    out, problems = [], []
    for number, raw in enumerate(rows, start=1):
        try:
            out.append(_instruction(raw, source))
        except _RowError as exc:
            problems.append(f"row {number}: {exc}")
    if problems:
        more = f" (and {len(problems) - _MAX_REPORTED} more)" if len(problems) > _MAX_REPORTED else ""
        raise DatasetError(
            f"{file}: {len(problems)} bad row(s), nothing imported: "
            + "; ".join(problems[:_MAX_REPORTED])
            + more
        )
    return out


def _instruction(raw: dict[str, Any], source: Dataset) -> Instruction:
    unknown = sorted(set(raw) - KNOWN_COLUMNS)
    if unknown:
        raise _RowError(f"unknown column(s) {', '.join(unknown)}")
    scene_id = str(raw.get("scene_id", "")).strip()
    if not scene_id:
        raise _RowError("no scene_id")
    try:
        scene = source.scene_row(scene_id)
    except DatasetError:
        raise _RowError(f"unknown scene id {scene_id!r}") from None
    text = str(raw.get("text", ""))
    if not text.strip():
        raise _RowError("empty text")
    cls = str(raw.get("instruction_class", "pick-and-place"))
    if cls not in INSTRUCTION_CLASSES:
        raise _RowError(f"unknown instruction class {cls!r} (known: {', '.join(INSTRUCTION_CLASSES)})")
    ambiguity = str(raw.get("ambiguity", "unambiguous"))
    if ambiguity not in AMBIGUITY_LABELS:
        raise _RowError(f"unknown ambiguity {ambiguity!r} (known: {', '.join(AMBIGUITY_LABELS)})")
    condition = str(raw.get("condition", ""))
    if condition not in CONDITIONS:
        raise _RowError(f"unknown condition {condition!r} (known: {', '.join(c for c in CONDITIONS if c)})")
    n_objects = int(scene["n_objects"])
    spans = _spans(raw.get("spans", []), text, n_objects)
    src, dst, named = (
        _index(raw.get(key), key, n_objects) for key in ("src_index", "dst_index", "named_index")
    )
    view = str(raw.get("view", "")) or _default_view(
        source, scene, [src, dst, named, *(s.object_index for s in spans)]
    )
    if view not in scene["views"]:
        raise _RowError(f"scene {scene_id!r} has no view {view!r} (has {', '.join(scene['views'])})")
    meta = {
        **_annotations(raw.get("meta")),
        "source": "imported",
        "instruction_id": str(raw.get("instruction_id", "")),
        "condition": condition,
    }
    name = raw.get("name")
    return Instruction(
        text=text,
        instruction_class=cls,
        spans=spans,
        ambiguity=ambiguity,
        src_index=src,
        dst_index=dst,
        named_index=named,
        name=None if name in (None, "") else str(name),
        scene_id=scene_id,
        view=view,
        meta=meta,
    )


def _annotations(raw: Any) -> dict[str, Any]:
    if raw is None or raw == "":
        return {}
    if isinstance(raw, str):
        try:
            raw = json.loads(raw)
        except json.JSONDecodeError as exc:
            raise _RowError(f"meta is not valid JSON: {exc}") from None
    if not isinstance(raw, dict):
        raise _RowError("meta must be a JSON object")
    clash = sorted(_RESERVED_META & set(raw))
    if clash:
        raise _RowError(f"meta may not set {', '.join(clash)} (the importer writes them)")
    return dict(raw)


def _spans(raw: Any, text: str, n_objects: int) -> tuple[EntitySpan, ...]:
    if isinstance(raw, str):
        try:
            raw = json.loads(raw)
        except json.JSONDecodeError as exc:
            raise _RowError(f"spans is not valid JSON: {exc}") from None
    if not isinstance(raw, list):
        raise _RowError("spans must be a JSON list of {start, end, entity_type, object_index}")
    spans = []
    for k, item in enumerate(raw):
        if not isinstance(item, dict) or not {"start", "end", "entity_type"} <= set(item):
            raise _RowError(f"span {k} needs start, end and entity_type")
        try:
            start, end = int(item["start"]), int(item["end"])
        except (TypeError, ValueError):
            raise _RowError(f"span {k} has non-integer offsets {item['start']!r}, {item['end']!r}") from None
        if not 0 <= start < end <= len(text):
            raise _RowError(f"span {k} [{start}, {end}) is out of range for a text of {len(text)} characters")
        if item["entity_type"] not in ENTITY_TYPES:
            raise _RowError(
                f"span {k} has unknown entity type {item['entity_type']!r} (known: {', '.join(ENTITY_TYPES)})"
            )
        index = _index(item.get("object_index"), f"span {k} object_index", n_objects)
        spans.append(
            EntitySpan(
                start=start,
                end=end,
                entity_type=str(item["entity_type"]),
                object_index=index,
                candidates=() if index is None else (index,),
            )
        )
    return tuple(sorted(spans, key=lambda s: s.start))


def _index(value: Any, what: str, n_objects: int) -> int | None:
    if value is None or value == "":
        return None
    try:
        index = int(value)
    except (TypeError, ValueError):
        raise _RowError(f"{what} {value!r} is not an integer") from None
    if not 0 <= index < n_objects:
        raise _RowError(f"{what} {index} is out of range (the scene has {n_objects} objects)")
    return index


def _default_view(source: Dataset, scene: dict[str, Any], targets: list[int | None]) -> str:
    wanted = {t for t in targets if t is not None}
    for view in scene["views"]:
        seen = {b.index for b in boxes_from_meta(read_view_meta(source.root, str(scene["dir"]), view))}
        if wanted <= seen:
            return str(view)
    return str(scene["views"][0])
