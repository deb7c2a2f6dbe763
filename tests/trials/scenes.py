"""A hand-built naming case for the trial tests: a table scene, naming scenes, instructions.

The table holds a cola can (the object to name), a wooden tray (where it
goes) and a soda can (its look-alike); each naming scene shows one object
alone, as the user shows it to the robot.
"""

from __future__ import annotations

from pathlib import Path

from toolkit.dataset.layout import SCENE_SPEC
from toolkit.language.records import EntitySpan, Instruction
from toolkit.sim.catalog import Catalog
from toolkit.sim.scene import SceneSpec, sample_scene
from toolkit.trials.records import TrialSpec

TABLE_OBJECTS = ("cola_can", "wooden_tray", "soda_can", "banana")
TABLE_SEED = 41
NAMING_SEED = 42
NAME = "Bob"
NAMING_TEXT = f"the name of the cola can is {NAME}"
PLACE_TEXT = f"put {NAME} on the wooden tray"


def write_scene(root: Path, scene: SceneSpec) -> str:
    folder = root / scene.scene_id
    folder.mkdir(parents=True, exist_ok=True)
    (folder / SCENE_SPEC).write_text(scene.to_json(), encoding="utf-8")
    return str(folder)


def table_scene(catalog: Catalog) -> SceneSpec:
    return sample_scene(
        TABLE_SEED, catalog, n_objects=len(TABLE_OBJECTS), include=TABLE_OBJECTS, scene_id="t0"
    )


def naming_scene(catalog: Catalog, shown: str) -> SceneSpec:
    return sample_scene(NAMING_SEED, catalog, n_objects=1, include=[shown], scene_id=f"t0-n-{shown}")


def index_of(scene: SceneSpec, catalog_id: str) -> int:
    return scene.catalog_ids.index(catalog_id)


def naming_spec(
    root: Path, catalog: Catalog, table: SceneSpec, *, shown: str, view: str = "front"
) -> TrialSpec:
    """Naming the cola can "Bob" while the user shows `shown` (the cola can, or by mistake another)."""
    scene = naming_scene(catalog, shown)
    start = NAMING_TEXT.index("the cola can")
    spans = (
        EntitySpan(start, start + len("the cola can"), "object_to_be_named", 0),
        EntitySpan(NAMING_TEXT.index(NAME), len(NAMING_TEXT), "name", 0),
    )
    instruction = Instruction(
        NAMING_TEXT,
        "naming-object",
        spans,
        named_index=0,
        name=NAME,
        scene_id=scene.scene_id,
        view=view,
        meta={"shows_scene_id": table.scene_id},
    )
    return TrialSpec(
        trial_id=f"t0-name-{shown}",
        kind="naming",
        condition="with_naming",
        instruction_id=f"t0-name-{shown}",
        scene_id=scene.scene_id,
        scene_dir=write_scene(root, scene),
        instruction=instruction.to_dict(),
        shows_index=index_of(table, "cola_can"),
    )


def place_spec(root: Path, table: SceneSpec, *, view: str, trial_id: str = "t0-w00") -> TrialSpec:
    """ "put Bob on the wooden tray" on the table scene."""
    can, tray = index_of(table, "cola_can"), index_of(table, "wooden_tray")
    dst = PLACE_TEXT.index("the wooden tray")
    spans = (EntitySpan(4, 4 + len(NAME), "name", can), EntitySpan(dst, len(PLACE_TEXT), "dst", tray))
    instruction = Instruction(
        PLACE_TEXT,
        "pick-and-place",
        spans,
        src_index=can,
        dst_index=tray,
        name=NAME,
        scene_id=table.scene_id,
        view=view,
    )
    return TrialSpec(
        trial_id=trial_id,
        kind="manipulation",
        condition="with_naming",
        instruction_id=trial_id,
        scene_id=table.scene_id,
        scene_dir=write_scene(root, table),
        instruction=instruction.to_dict(),
    )
