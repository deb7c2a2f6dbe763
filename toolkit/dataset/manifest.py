"""The dataset manifest: what a dataset is, how it was made, and which shards are complete.

`manifest.json` is rewritten atomically (temporary file + rename) after
each shard lands, so a killed run leaves a manifest that lists exactly the
shards whose parquet files are in place; a resumed run redoes the others.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from toolkit.dataset.layout import MANIFEST, write_json_atomic
from toolkit.errors import DatasetError

FORMAT_VERSION = 1
DATASET_KINDS = ("generated", "eval", "imported")


@dataclass(frozen=True)
class ShardEntry:
    """A complete shard: its folder name, the scenes it holds and its instruction count."""

    name: str
    scene_ids: tuple[str, ...]
    instructions: int

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "scene_ids": list(self.scene_ids), "instructions": self.instructions}


@dataclass
class Manifest:
    """Mutable while a dataset is being written; `save` persists it atomically."""

    kind: str
    config: dict[str, Any]
    seed: int
    shards: list[ShardEntry] = field(default_factory=list)
    counts: dict[str, Any] = field(default_factory=dict)
    complete: bool = False
    format_version: int = FORMAT_VERSION

    @property
    def completed_scene_ids(self) -> list[str]:
        return [s for shard in self.shards for s in shard.scene_ids]

    @property
    def shard_names(self) -> set[str]:
        return {s.name for s in self.shards}

    def add_shard(
        self,
        entry: ShardEntry,
        scene_rows: Iterable[dict[str, Any]],
        instruction_rows: Iterable[dict[str, Any]],
    ) -> None:
        if entry.name in self.shard_names:
            raise DatasetError(f"shard {entry.name} is already in the manifest")
        self.shards.append(entry)
        self.shards.sort(key=lambda s: s.name)
        _merge_counts(self.counts, scene_rows, instruction_rows)

    def to_dict(self) -> dict[str, Any]:
        return {
            "format_version": self.format_version,
            "kind": self.kind,
            "config": self.config,
            "seed": self.seed,
            "complete": self.complete,
            "counts": self.counts,
            "shards": [s.to_dict() for s in self.shards],
            "completed_scene_ids": self.completed_scene_ids,
        }

    def save(self, root: Path) -> None:
        write_json_atomic(Path(root) / MANIFEST, self.to_dict())

    @classmethod
    def load(cls, root: Path) -> Manifest:
        path = Path(root) / MANIFEST
        if not Path(root).is_dir():
            raise DatasetError(f"dataset directory {root} does not exist")
        try:
            raw = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError as exc:
            raise DatasetError(f"{root} is not a dataset: it has no {MANIFEST}") from exc
        except (OSError, json.JSONDecodeError) as exc:
            raise DatasetError(f"cannot read {path}: {exc}") from exc
        try:
            if raw["format_version"] != FORMAT_VERSION:
                raise DatasetError(
                    f"{path}: format version {raw['format_version']} is not supported "
                    f"(this toolkit reads {FORMAT_VERSION})"
                )
            shards = [
                ShardEntry(
                    name=str(s["name"]), scene_ids=tuple(s["scene_ids"]), instructions=int(s["instructions"])
                )
                for s in raw["shards"]
            ]
            return cls(
                kind=str(raw["kind"]),
                config=dict(raw["config"]),
                seed=int(raw["seed"]),
                shards=shards,
                counts=dict(raw["counts"]),
                complete=bool(raw["complete"]),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise DatasetError(f"{path} is malformed: {exc!r}") from exc


def _merge_counts(
    counts: dict[str, Any], scene_rows: Iterable[dict[str, Any]], instruction_rows: Iterable[dict[str, Any]]
) -> None:
    scene_kinds = Counter(str(r["kind"]) for r in scene_rows)
    counts["scenes"] = counts.get("scenes", 0) + scene_kinds.get("table", 0)
    counts["naming_scenes"] = counts.get("naming_scenes", 0) + scene_kinds.get("naming", 0)
    rows = list(instruction_rows)
    counts["instructions"] = counts.get("instructions", 0) + len(rows)
    for key, column in (("by_class", "instruction_class"), ("by_ambiguity", "ambiguity")):
        table = Counter(counts.get(key, {}))
        table.update(str(r[column]) for r in rows)
        counts[key] = dict(sorted(table.items()))
    by_condition = counts.setdefault("by_condition", {})
    for r in rows:
        condition = str(r["condition"]) or "train"
        cell = by_condition.setdefault(condition, {"instructions": 0, "by_class": {}, "by_ambiguity": {}})
        cell["instructions"] += 1
        for key, column in (("by_class", "instruction_class"), ("by_ambiguity", "ambiguity")):
            cell[key][str(r[column])] = cell[key].get(str(r[column]), 0) + 1
        if r["instruction_class"] == "pick-and-place":
            # How the source would rest on the destination (awkward = the stress share).
            placements = cell.setdefault("by_placement", {})
            placement = str(r.get("placement") or "unknown")
            placements[placement] = placements.get(placement, 0) + 1


def open_or_create(out_dir: Path, *, kind: str, config: dict[str, Any], seed: int) -> Manifest:
    """The manifest of `out_dir` to resume (same kind and config), or a new one in an empty directory.

    DatasetError, touching nothing, when the directory holds another dataset
    or files that are not a dataset.
    """
    out_dir = Path(out_dir)
    wanted = json.loads(json.dumps(config))  # tuples become lists, as they come back from the file
    if (out_dir / MANIFEST).exists():
        manifest = Manifest.load(out_dir)
        if manifest.kind != kind or manifest.config != wanted:
            differing = sorted(
                k for k in set(wanted) | set(manifest.config) if wanted.get(k) != manifest.config.get(k)
            )
            raise DatasetError(
                f"{out_dir} holds a different dataset (kind {manifest.kind!r}, differing config "
                f"keys: {', '.join(differing) or 'none'}); choose another output directory"
            )
        return manifest
    if out_dir.exists() and any(out_dir.iterdir()):
        raise DatasetError(f"{out_dir} exists, is not empty and has no {MANIFEST}: refusing to write into it")
    out_dir.mkdir(parents=True, exist_ok=True)
    manifest = Manifest(kind=kind, config=wanted, seed=seed)
    manifest.save(out_dir)
    return manifest
