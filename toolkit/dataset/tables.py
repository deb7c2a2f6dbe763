"""The parquet indexes: one row per scene (`scenes.parquet`), one per instruction.

Instruction rows mirror `toolkit.language.records.Instruction`; spans and
meta are JSON strings (a list of span dicts, a dict). `condition` is ""
for training data and `without_naming` / `with_naming` in an eval set.
Scene rows give the scene's folder (relative to the dataset root), its
views, and for a naming scene (one object shown alone) which object of
which table scene it shows.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from toolkit.errors import DatasetError
from toolkit.language.records import EntitySpan, Instruction

CONDITIONS = ("", "without_naming", "with_naming")
SCENE_KINDS = ("table", "naming")

SCENES_SCHEMA = pa.schema(
    [
        ("scene_id", pa.string()),
        ("scene_index", pa.int64()),
        ("seed", pa.int64()),
        ("kind", pa.string()),
        ("n_objects", pa.int64()),
        ("catalog_ids", pa.list_(pa.string())),
        ("views", pa.list_(pa.string())),
        ("dir", pa.string()),
        ("shows_scene_id", pa.string()),
        ("shows_index", pa.int64()),
    ]
)

INSTRUCTIONS_SCHEMA = pa.schema(
    [
        ("instruction_id", pa.string()),
        ("scene_id", pa.string()),
        ("view", pa.string()),
        ("condition", pa.string()),
        ("text", pa.string()),
        ("instruction_class", pa.string()),
        ("ambiguity", pa.string()),
        ("spans_json", pa.string()),
        ("src_index", pa.int64()),
        ("dst_index", pa.int64()),
        ("named_index", pa.int64()),
        ("name", pa.string()),
        ("template_id", pa.string()),
        ("placement", pa.string()),
        ("meta_json", pa.string()),
    ]
)


def scene_row(
    *,
    scene_id: str,
    scene_index: int,
    seed: int,
    catalog_ids: Sequence[str],
    views: Sequence[str],
    scene_dir: str,
    kind: str = "table",
    shows: tuple[str, int] | None = None,
) -> dict[str, Any]:
    return {
        "scene_id": scene_id,
        "scene_index": scene_index,
        "seed": seed,
        "kind": kind,
        "n_objects": len(catalog_ids),
        "catalog_ids": list(catalog_ids),
        "views": list(views),
        "dir": scene_dir,
        "shows_scene_id": None if shows is None else shows[0],
        "shows_index": None if shows is None else shows[1],
    }


def instruction_row(instruction: Instruction, *, instruction_id: str, condition: str = "") -> dict[str, Any]:
    if condition not in CONDITIONS:
        raise DatasetError(
            f"unknown condition {condition!r} (known: {', '.join(c for c in CONDITIONS if c)})"
        )
    return {
        "instruction_id": instruction_id,
        "scene_id": instruction.scene_id,
        "view": instruction.view,
        "condition": condition,
        "text": instruction.text,
        "instruction_class": instruction.instruction_class,
        "ambiguity": instruction.ambiguity,
        "spans_json": json.dumps([s.to_dict() for s in instruction.spans], ensure_ascii=False),
        "src_index": instruction.src_index,
        "dst_index": instruction.dst_index,
        "named_index": instruction.named_index,
        "name": instruction.name,
        "template_id": instruction.template_id,
        "placement": instruction.placement,
        "meta_json": json.dumps(instruction.meta, ensure_ascii=False, sort_keys=True),
    }


def instruction_from_row(row: dict[str, Any]) -> Instruction:
    """The record of a row; `meta` also carries `instruction_id` and `condition`."""
    meta = dict(json.loads(row["meta_json"] or "{}"))
    meta["instruction_id"] = row["instruction_id"]
    meta["condition"] = row["condition"]
    return Instruction(
        text=row["text"],
        instruction_class=row["instruction_class"],
        spans=tuple(EntitySpan.from_dict(s) for s in json.loads(row["spans_json"])),
        ambiguity=row["ambiguity"],
        src_index=row["src_index"],
        dst_index=row["dst_index"],
        named_index=row["named_index"],
        name=row["name"],
        template_id=row["template_id"] or "",
        scene_id=row["scene_id"],
        view=row["view"],
        # Datasets made before the column existed lack it: not known.
        placement=row.get("placement") or "",
        meta=meta,
    )


def write_table_atomic(path: Path, rows: Sequence[dict[str, Any]], schema: pa.Schema) -> None:
    """Write rows as parquet to a temporary name, then rename into place."""
    tmp = path.with_name(path.name + ".tmp")
    table = pa.Table.from_pylist(list(rows), schema=schema)
    pq.write_table(table, tmp, compression="zstd")
    os.replace(tmp, path)


def read_rows(path: Path) -> list[dict[str, Any]]:
    try:
        return list(pq.read_table(path).to_pylist())
    except (OSError, pa.ArrowException) as exc:
        raise DatasetError(f"cannot read table {path}: {exc}") from exc
