"""Committed instruction sets: instructions with the specs of the scenes they are about, rendered on demand.

A set is small enough to live in a repository (no images): the scenes are
SceneSpec JSON files, which rebuild the exact physics state, so rendering
them again gives the images the instructions were written against. Layout
of a set folder SET:

    SET/set.json                 {"name", "description", "render": {"width", "height"}, "source"}
    SET/scenes/<scene_id>.json   one SceneSpec per scene (toolkit.sim.scene)
    SET/instructions.jsonl       one instruction per line in the importer's format
                                 (toolkit.dataset.importer), each with its `view`

`materialize(SET, cache_root)` renders the views the instructions use into
`cache_root/<name>-<digest>/scenes` (a dataset holding only scenes), imports
the instructions from there into `cache_root/<name>-<digest>/set` (so every
row is checked as any import is) and returns that dataset's folder. The
digest covers every file of the set, so an edited set is rendered again and
an unchanged one is reused.
"""

from __future__ import annotations

import hashlib
import json
import logging
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from toolkit.dataset.layout import (
    INSTRUCTIONS_TABLE,
    MANIFEST,
    SCENES_TABLE,
    scene_rel_dir,
    shard_dir,
    shard_name,
)
from toolkit.dataset.manifest import Manifest, ShardEntry
from toolkit.dataset.tables import INSTRUCTIONS_SCHEMA, SCENES_SCHEMA, scene_row, write_table_atomic
from toolkit.errors import DatasetError

log = logging.getLogger(__name__)

SET_FILE = "set.json"
SCENES_DIR = "scenes"
INSTRUCTIONS_FILE = "instructions.jsonl"


@dataclass(frozen=True)
class InstructionSet:
    """A set folder as read: its description, scene spec files and instruction rows."""

    root: Path
    name: str
    width: int
    height: int
    scene_files: dict[str, Path]
    rows: tuple[dict[str, Any], ...]
    source: dict[str, Any]

    def views_of(self, scene_id: str) -> tuple[str, ...]:
        """The views the set's instructions use in one scene, in camera order."""
        from toolkit.sim.cameras import VIEW_NAMES

        used = {str(r["view"]) for r in self.rows if r["scene_id"] == scene_id}
        return tuple(v for v in VIEW_NAMES if v in used)

    def digest(self) -> str:
        """SHA-256 (first 12 hex digits) over every file of the set."""
        h = hashlib.sha256()
        for path in sorted(p for p in self.root.rglob("*") if p.is_file()):
            h.update(path.relative_to(self.root).as_posix().encode())
            h.update(path.read_bytes())
        return h.hexdigest()[:12]


def is_instruction_set(path: Path) -> bool:
    return (Path(path) / SET_FILE).is_file()


def read_instruction_set(root: Path) -> InstructionSet:
    """Read and check a set folder; DatasetError naming the file and the problem."""
    root = Path(root)
    described = _json(root / SET_FILE)
    try:
        name = str(described["name"])
        width, height = int(described["render"]["width"]), int(described["render"]["height"])
    except (KeyError, TypeError, ValueError) as exc:
        raise DatasetError(f"{root / SET_FILE} needs name and render.width/height: {exc!r}") from None
    scene_files = {p.stem: p for p in sorted((root / SCENES_DIR).glob("*.json"))}
    from toolkit.dataset.importer import read_rows

    rows = tuple(read_rows(root / INSTRUCTIONS_FILE))
    problems = []
    for number, row in enumerate(rows, start=1):
        if row.get("scene_id") not in scene_files:
            problems.append(f"row {number}: scene {row.get('scene_id')!r} has no spec in {root / SCENES_DIR}")
        if not row.get("view"):
            problems.append(f"row {number}: no view (a committed set names the view of every instruction)")
    if problems:
        raise DatasetError(f"{root / INSTRUCTIONS_FILE}: " + "; ".join(problems))
    return InstructionSet(
        root=root,
        name=name,
        width=width,
        height=height,
        scene_files=scene_files,
        rows=rows,
        source=dict(described.get("source", {})),
    )


def materialize(root: Path, cache_root: Path, *, on_scene: Callable[[str], None] | None = None) -> Path:
    """The dataset folder of a set, rendered and imported under `cache_root` (reused when unchanged)."""
    from toolkit.dataset.importer import import_instructions

    instruction_set = read_instruction_set(root)
    base = Path(cache_root) / f"{instruction_set.name}-{instruction_set.digest()}"
    done = base / "set"
    if (done / MANIFEST).exists() and Manifest.load(done).complete:
        return done
    if base.exists():
        shutil.rmtree(base)  # an interrupted earlier build of this very set: start over
    scenes = base / "scenes"
    render_scenes(instruction_set, scenes, on_scene=on_scene)
    import_instructions(scenes, instruction_set.root / INSTRUCTIONS_FILE, out_dir=done)
    return done


def render_scenes(
    instruction_set: InstructionSet, out_dir: Path, *, on_scene: Callable[[str], None] | None = None
) -> Manifest:
    """Render the set's scenes (the views its instructions use) as a dataset with no instructions."""
    from toolkit.dataset.rendering import RenderSettings, render_and_store
    from toolkit.sim.catalog import default_catalog
    from toolkit.sim.scene import SceneSpec

    catalog = default_catalog()
    shard = shard_name(0)
    rows = []
    for order, (scene_id, path) in enumerate(instruction_set.scene_files.items()):
        views = instruction_set.views_of(scene_id)
        if not views:
            log.info(
                "scene %s of set %s is used by no instruction; not rendered", scene_id, instruction_set.name
            )
            continue
        spec = SceneSpec.load(path)
        settings = RenderSettings(views=views, width=instruction_set.width, height=instruction_set.height)
        rel = scene_rel_dir(shard, scene_id)
        render_and_store(spec, catalog, settings, root=out_dir, scene_rel=rel)
        rows.append(
            scene_row(
                scene_id=scene_id,
                scene_index=order,
                seed=spec.seed,
                catalog_ids=spec.catalog_ids,
                views=views,
                scene_dir=rel,
            )
        )
        if on_scene is not None:
            on_scene(scene_id)
    folder = shard_dir(out_dir, 0)
    write_table_atomic(folder / SCENES_TABLE, rows, SCENES_SCHEMA)
    write_table_atomic(folder / INSTRUCTIONS_TABLE, [], INSTRUCTIONS_SCHEMA)
    manifest = Manifest(
        kind="eval",
        config={"instruction_set": instruction_set.name, "digest": instruction_set.digest()},
        seed=0,
    )
    manifest.add_shard(
        ShardEntry(name=shard, scene_ids=tuple(r["scene_id"] for r in rows), instructions=0), rows, []
    )
    manifest.complete = True
    manifest.save(out_dir)
    return manifest


def _json(path: Path) -> dict[str, Any]:
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise DatasetError(f"cannot read {path}: {exc}") from exc
    if not isinstance(raw, dict):
        raise DatasetError(f"{path} must hold a JSON object")
    return raw
