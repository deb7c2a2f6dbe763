"""Where a dataset's files live (see the package docstring for the whole layout).

Paths stored in the parquet indexes are relative to the dataset directory,
with forward slashes, so a dataset can be moved or copied as a folder.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

MANIFEST = "manifest.json"
SHARDS = "shards"
SCENES_TABLE = "scenes.parquet"
# Renamed into place last: a shard is complete exactly when this file exists.
INSTRUCTIONS_TABLE = "instructions.parquet"
SCENE_SPEC = "scene.json"


def shard_name(index: int) -> str:
    return f"shard-{index:05d}"


def shard_dir(root: Path, index: int) -> Path:
    return root / SHARDS / shard_name(index)


def scene_rel_dir(shard: str, scene_id: str) -> str:
    return f"{SHARDS}/{shard}/scenes/{scene_id}"


def view_files(scene_rel: str, view: str) -> dict[str, str]:
    """Relative paths of one view's files: rgb, depth, mask PNGs and the JSON of boxes/cameras."""
    return {
        "rgb": f"{scene_rel}/{view}.rgb.png",
        "depth": f"{scene_rel}/{view}.depth.png",
        "mask": f"{scene_rel}/{view}.mask.png",
        "meta": f"{scene_rel}/{view}.json",
    }


def write_json_atomic(path: Path, payload: Any) -> None:
    """Write JSON to a temporary file and rename it over `path` (readers never see half a file)."""
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", encoding="utf-8") as handle:
        json.dump(payload, handle, indent=1, sort_keys=True)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)
